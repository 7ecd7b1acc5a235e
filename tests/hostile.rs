//! T0: hostile input as property tests (the stable-toolchain half of tools/fuzz): the SLCAN
//! link, the CAN decoder, board.toml, the noise-model file and the rate CSV never panic and
//! name the place of an error; sequence accounting stays exact under drops, duplicates and
//! reordering.

use gyrobridge::protocol::LinkCounters;
use gyrobridge::protocol::can::{CanDecoder, CanFrame};
use gyrobridge::protocol::codec::{CanHost, Codec};
use gyrobridge::protocol::seq::SeqTracker;
use proptest::prelude::*;
use std::path::Path;

/// Edits a valid text: replace, delete or insert characters at random places.
fn mangle(text: &str, edits: &[(prop::sample::Index, u8, char)]) -> String {
    let mut s: Vec<char> = text.chars().collect();
    for (at, op, c) in edits {
        let i = at.index(s.len() + 1);
        match op % 3 {
            0 if i < s.len() => s[i] = *c,
            1 if i < s.len() => {
                s.remove(i);
            }
            _ => s.insert(i.min(s.len()), *c),
        }
    }
    s.into_iter().collect()
}

const BOARD: &str = include_str!("../board.toml");
const MODEL: &str = "rate_hz = 1000.0\nwhite_correlation = [[1.0, 0.2], [0.2, 1.0]]\n\n[[gyro]]\nname = \"a\"\narw_dpsh = 0.3\nbias_instability_dph = 8.0\nrrw_dphsh = 30.0\n\n[[gyro]]\narw_dpsh = 0.3\nbias_instability_dph = 8.0\nrrw_dphsh = 30.0\n";

fn csv() -> String {
    let mut s = String::from("time_s,g0,g1\n");
    for k in 0..20 {
        s.push_str(&format!(
            "{},{},{}\n",
            k as f64 * 0.001,
            0.01 * k as f64,
            -0.5
        ));
    }
    s
}

fn edits() -> impl Strategy<Value = Vec<(prop::sample::Index, u8, char)>> {
    prop::collection::vec(
        (
            any::<prop::sample::Index>(),
            any::<u8>(),
            prop::sample::select(vec![
                '=', '[', ']', '"', '\n', ',', '-', '1', 'e', '.', ' ', 'x', '\u{e9}',
            ]),
        ),
        0..12,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn sequence_accounting_is_exact_under_drops_duplicates_and_reordering(
        n in 2u32..400,
        start in any::<u32>(),
        ops in prop::collection::vec((any::<prop::sample::Index>(), 0u8..3), 0..40),
    ) {
        // In-order numbers from `start`; then drop, duplicate or swap with the next one
        // (never the first or the last, so the span is known).
        let mut seqs: Vec<u32> = (0..n).map(|k| start.wrapping_add(k)).collect();
        for (at, op) in &ops {
            let i = 1 + at.index(seqs.len().saturating_sub(2).max(1));
            if i + 1 >= seqs.len() { continue; }
            let (first, last) = (start, start.wrapping_add(n - 1));
            match op {
                0 if seqs[i] == first || seqs[i] == last => {}
                0 => { let s = seqs[i]; seqs.retain(|&x| x != s); }
                1 => { let s = seqs[i]; seqs.insert(i, s); }
                _ if seqs[i + 1] == last || seqs[i] == first => {}
                _ => seqs.swap(i, i + 1),
            }
        }
        let distinct = seqs.iter().collect::<std::collections::BTreeSet<_>>().len() as u64;
        let (dups, dropped) = (seqs.len() as u64 - distinct, u64::from(n) - distinct);
        let mut t = SeqTracker::default();
        let mut c = LinkCounters::default();
        let mut received = 0u64;
        for &s in &seqs {
            if t.track(s, &mut c) { received += 1; }
        }
        prop_assert_eq!(c.seq_resets, 0);
        prop_assert_eq!(received + c.frames_lost, u64::from(n), "{:?}", c);
        prop_assert_eq!(c.frames_lost, dropped);
        prop_assert_eq!(c.duplicates, dups);
    }

    #[test]
    fn the_slcan_link_survives_any_bytes(
        bytes in prop::collection::vec(any::<u8>(), 0..3000),
        cut in 1usize..64,
    ) {
        let mut host = CanHost::slcan(0x100, Some(6), true);
        for chunk in bytes.chunks(cut) {
            host.push(chunk);
            while let Some(ev) = host.poll_ref() {
                let _ = ev.to_event();
            }
        }
        prop_assert_eq!(host.counters().bytes, bytes.len() as u64);
    }

    #[test]
    fn the_can_decoder_survives_any_frames(
        frames in prop::collection::vec((0u32..0x60, any::<[u8; 8]>(), 0u8..9), 0..300),
    ) {
        let mut dec = CanDecoder::new(0x100);
        for (off, data, len) in &frames {
            let f = CanFrame::new(0x100 + off, &data[..usize::from(*len)]).unwrap();
            let _ = dec.result_part(&f);
            let _ = dec.push(&f);
        }
        let c = dec.counters();
        prop_assert!(c.frames <= frames.len() as u64);
    }

    #[test]
    fn board_toml_errors_name_the_file(e in edits()) {
        let text = mangle(BOARD, &e);
        if let Err(err) = gyrobridge::board::BoardFile::parse(Path::new("board.toml"), &text) {
            prop_assert!(err.to_string().starts_with("board.toml:"), "{}", err);
        }
    }

    #[test]
    fn noise_model_errors_name_the_file(e in edits()) {
        let text = mangle(MODEL, &e);
        match gyrobridge::noise::NoiseModel::parse(Path::new("m.toml"), &text) {
            Ok(m) => { let _ = m.to_toml(); }
            Err(err) => prop_assert!(err.starts_with("m.toml"), "{}", err),
        }
    }

    #[test]
    fn rate_csv_errors_name_the_file(e in edits()) {
        let text = mangle(&csv(), &e);
        let parsed = gyrobridge::noise::csv::parse(Path::new("r.csv"), &text);
        match &parsed {
            Ok(r) => prop_assert!(r.dt_s > 0.0 && r.dt_s.is_finite()),
            Err(err) => prop_assert!(err.starts_with("r.csv"), "{}", err),
        }
        // Read from a file as it streams: the same record or the same error.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.csv");
        std::fs::write(&path, &text).unwrap();
        let read = gyrobridge::noise::csv::read(&path).map_err(|e| e.replace(&*path.to_string_lossy(), "r.csv"));
        prop_assert_eq!(read, parsed.map_err(|e| e.to_string()));
    }
}

/// Per chunk of a session, the messages of `topic` in it (the walk's progress marks each
/// chunk's end).
fn per_chunk(bytes: &[u8], topic: &str) -> Vec<u64> {
    use gyrobridge::session::mcap_read::{Rec, walk};
    let mut topics = std::collections::BTreeMap::new();
    let mut counts = vec![0u64];
    walk(std::io::Cursor::new(bytes), bytes.len() as u64, &mut |r| {
        match r {
            Rec::Channel { id, topic, .. } => {
                topics.insert(id, topic);
            }
            Rec::Message { channel_id, .. }
                if topics.get(&channel_id).map(String::as_str) == Some(topic) =>
            {
                *counts.last_mut().unwrap() += 1;
            }
            Rec::Progress { .. } => counts.push(0),
            _ => {}
        }
        Ok(())
    })
    .unwrap();
    counts
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// One flipped bit anywhere in a recorded session: reading it neither aborts nor
    /// panics, loses at most the one chunk the bit is in, and never loses or changes
    /// anything silently.
    #[test]
    fn a_session_with_a_flipped_bit_reads_everything_outside_the_damage(
        uart in any::<bool>(),
        at in any::<prop::sample::Index>(),
        bit in 0u8..8,
    ) {
        let name = if uart { "uart-v0.1.mcap" } else { "slcan-v0.1.mcap" };
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name);
        let good = std::fs::read(&path).unwrap();
        let whole = gyrobridge::session::read(&path).unwrap();
        let raw_per_chunk = per_chunk(&good, "/link/raw");
        let mut bad = good.clone();
        let i = at.index(bad.len());
        bad[i] ^= 1 << bit;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("flipped.mcap");
        std::fs::write(&p, &bad).unwrap();
        match gyrobridge::session::read(&p) {
            Err(e) => {
                // Only a damaged magic makes it not an MCAP file at all.
                prop_assert!(i < 8, "byte {}: {}", i, e);
            }
            Ok(s) => {
                let lost = whole.raw.len() - s.raw.len().min(whole.raw.len());
                let largest = *raw_per_chunk.iter().max().unwrap() as usize;
                prop_assert!(lost <= largest, "byte {}: {} link reads lost, a chunk holds {}", i, lost, largest);
                if lost > 0 {
                    prop_assert!(
                        !s.skipped.is_empty() || s.stopped_at.is_some(),
                        "byte {}: {} link reads lost without a word", i, lost
                    );
                }
                // What was read is what was recorded, or the damage is reported (a chunk's
                // CRC tells; its records are still read, each on its own).
                let same = s.raw.iter().filter(|r| whole.raw.iter().any(|w| w.data == r.data && w.rx_ns == r.rx_ns)).count();
                prop_assert!(same == s.raw.len() || !s.skipped.is_empty(), "byte {}: a changed read unreported", i);
            }
        }
    }
}
