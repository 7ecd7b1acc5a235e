//! T0: the protocol against protocol/vectors (written by an independent Python
//! implementation) and property tests: round trip, chunking invariance, resync, no panic.

use gyrobridge_protocol::*;
use proptest::prelude::*;
use serde_json::{Value, json};

fn event_json(e: &Event) -> Value {
    match e {
        Event::Error(d) => json!({"error": match d.kind {
            DecodeErrorKind::Cobs
            | DecodeErrorKind::TooShort { .. }
            | DecodeErrorKind::Line { .. }
            | DecodeErrorKind::Record { .. } => "framing",
            DecodeErrorKind::Bus { .. } => "bus",
            DecodeErrorKind::Oversize => "oversize",
            DecodeErrorKind::Crc { .. } => "crc",
            DecodeErrorKind::Version { .. } => "version",
            DecodeErrorKind::UnknownType { .. } => "unknown_type",
            DecodeErrorKind::Payload { .. } => "payload",
        }}),
        Event::Frame(f) => {
            let mut v = match &f.message {
                Message::BoardInfo(b) => json!({"type": "board_info", "serial": b.serial,
                    "firmware": b.firmware, "sample_rate_hz": b.sample_rate_hz,
                    "tick_rate_hz": b.tick_rate_hz, "adc_bits": b.adc_bits,
                    "polarity": b.polarity, "has_temperature": b.has_temperature,
                    "vref_v": f64::from(b.vref_v),
                    "channels": b.channels.iter().map(|c| json!([f64::from(c.scale_factor_mv_per_dps), f64::from(c.null_v)])).collect::<Vec<_>>()}),
                Message::Sample(s) => json!({"type": "sample", "tick": s.tick,
                    "counts": s.counts.as_slice(), "temperature_centi_c": s.temperature_centi_c}),
                Message::Result(r) => json!({"type": "result", "sample_seq": r.sample_seq,
                    "fused_rate_dps": f64::from(r.fused_rate_dps),
                    "fused_sigma_dps": f64::from(r.fused_sigma_dps),
                    "gyros": r.gyros.iter().map(|g| json!([f64::from(g.drift_dps), f64::from(g.drift_sigma_dps)])).collect::<Vec<_>>()}),
                Message::Command(c) => {
                    let (name, arg) = match c {
                        Command::Start => ("start", 0),
                        Command::Stop => ("stop", 0),
                        Command::SetRate { hz } => ("set_rate", *hz),
                        Command::RequestInfo => ("request_info", 0),
                    };
                    json!({"type": "command", "command": name, "arg": arg})
                }
                Message::Ack(a) => json!({"type": "ack", "command_seq": a.command_seq,
                    "command": a.command, "status": match a.status {
                        AckStatus::Ok => "ok", AckStatus::UnknownCommand => "unknown_command",
                        AckStatus::BadArgument => "bad_argument", AckStatus::Busy => "busy"}}),
                Message::Status(s) => json!({"type": "status", "level": match s.level {
                        Level::Info => "info", Level::Warning => "warning", Level::Error => "error"},
                    "code": s.code, "text": s.text}),
            };
            v["seq"] = json!(f.seq);
            json!({"frame": v})
        }
    }
}

fn decode_all(bytes: &[u8]) -> (Vec<Event>, LinkCounters) {
    let mut d = Decoder::new();
    d.push(bytes);
    let mut out = Vec::new();
    while let Some(e) = d.poll() {
        out.push(e);
    }
    (out, *d.counters())
}

/// `bytes` decoded as if read in pieces, cut at the `cuts` (indices into the bytes, in any
/// order): the events and the counts.
fn decode_in_pieces(bytes: &[u8], cuts: &[prop::sample::Index]) -> (Vec<Event>, LinkCounters) {
    let mut at: Vec<usize> = cuts.iter().map(|i| i.index(bytes.len() + 1)).collect();
    at.sort_unstable();
    let mut d = Decoder::new();
    let mut got = Vec::new();
    let mut prev = 0;
    for &c in at.iter().chain(std::iter::once(&bytes.len())) {
        d.push(&bytes[prev..c]);
        prev = c;
        while let Some(e) = d.poll() {
            got.push(e);
        }
    }
    (got, *d.counters())
}

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

#[test]
fn vectors_decode_as_the_spec_says() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/vectors/uart-v1.json");
    let file: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let vectors = file["vectors"].as_array().unwrap();
    assert!(vectors.len() >= 20);
    for v in vectors {
        let name = v["name"].as_str().unwrap();
        let (events, counters) = decode_all(&hex(v["hex"].as_str().unwrap()));
        let got: Vec<Value> = events.iter().map(event_json).collect();
        assert_eq!(&Value::Array(got), &v["events"], "vector {name}");
        // The counts a vector states, where it states them.
        let counted = serde_json::to_value(counters).unwrap();
        if let Some(want) = v.get("counters").and_then(Value::as_object) {
            for (k, n) in want {
                assert_eq!(&counted[k], n, "vector {name}: {k}");
            }
        }
    }
}

#[test]
fn valid_vectors_reencode_to_the_same_bytes() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/vectors/uart-v1.json");
    let file: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    for v in file["vectors"].as_array().unwrap() {
        let bytes = hex(v["hex"].as_str().unwrap());
        let (events, c) = decode_all(&bytes);
        if c.resyncs > 0
            || c.duplicates > 0
            || c.payload_errors > 0
            || c.unknown_types > 0
            || c.version_errors > 0
        {
            continue;
        }
        let mut again = Vec::new();
        let mut scratch = Vec::new();
        for e in &events {
            let Event::Frame(f) = e else { unreachable!() };
            encode_frame(f.seq, &f.message, &mut scratch, &mut again);
        }
        let trimmed: Vec<u8> = bytes
            .iter()
            .copied()
            .skip_while(|&b| b == 0)
            .collect::<Vec<_>>();
        let mut collapsed = Vec::new();
        for b in trimmed {
            if !(b == 0 && collapsed.last() == Some(&0)) {
                collapsed.push(b);
            }
        }
        assert_eq!(again, collapsed, "vector {}", v["name"]);
    }
}

#[test]
fn decode_errors_name_the_stream_offset() {
    let mut bytes = vec![0x13, 0x37, 0x00];
    let mut scratch = Vec::new();
    let good_at = bytes.len();
    encode_frame(
        1,
        &Message::Command(Command::Start),
        &mut scratch,
        &mut bytes,
    );
    let bad_at = bytes.len();
    encode_frame(
        2,
        &Message::Command(Command::Stop),
        &mut scratch,
        &mut bytes,
    );
    bytes[bad_at + 3] ^= 0x40;
    let (events, c) = decode_all(&bytes);
    let Event::Error(e) = &events[0] else {
        panic!()
    };
    assert_eq!(e.offset, 0);
    assert!(matches!(events[1], Event::Frame(_)));
    let Event::Error(e) = &events[2] else {
        panic!()
    };
    assert_eq!(e.offset, bad_at as u64, "{e}");
    assert!(e.to_string().contains(&format!("offset {bad_at}")), "{e}");
    assert_eq!((c.crc_errors + c.framing_errors, c.frames), (2, 1));
    let _ = good_at;
}

#[test]
fn sequence_gaps_and_wrap_are_counted() {
    let mut bytes = Vec::new();
    let mut scratch = Vec::new();
    for seq in [u32::MAX - 1, u32::MAX, 0, 1, 5, 5, 6] {
        encode_frame(
            seq,
            &Message::Command(Command::Start),
            &mut scratch,
            &mut bytes,
        );
    }
    let (events, c) = decode_all(&bytes);
    assert_eq!(events.len(), 6);
    assert_eq!((c.seq_gaps, c.frames_lost, c.duplicates), (1, 3, 1));
}

fn arb_message() -> impl Strategy<Value = Message> {
    let counts = prop::collection::vec(0i32..(1 << 24), 1..=MAX_GYROS);
    let signed = prop::collection::vec(-(1i32 << 23)..(1 << 23), 1..=MAX_GYROS);
    prop_oneof![
        (any::<u32>(), counts, prop::option::of(any::<i16>())).prop_map(|(tick, c, t)| {
            Message::Sample(Sample {
                tick,
                counts: Counts::from_slice(&c).unwrap(),
                temperature_centi_c: t,
            })
        }),
        (any::<u32>(), signed).prop_map(|(tick, c)| Message::Sample(Sample {
            tick,
            counts: Counts::from_slice(&c).unwrap(),
            temperature_centi_c: None,
        })),
        (
            "[A-Z0-9-]{0,16}",
            1u32..100_000,
            1u32..,
            8u8..=24,
            prop::collection::vec((0.1f32..100.0, 0.0f32..5.0), 1..=MAX_GYROS)
        )
            .prop_map(
                |(serial, rate, tick, bits, ch)| Message::BoardInfo(BoardInfo {
                    serial: bounded(&serial),
                    firmware: [1, 2, 3],
                    sample_rate_hz: rate,
                    tick_rate_hz: tick,
                    adc_bits: bits,
                    polarity: Polarity::Bipolar,
                    has_temperature: true,
                    vref_v: 3.3,
                    channels: ch
                        .into_iter()
                        .map(|(s, n)| ChannelInfo {
                            scale_factor_mv_per_dps: s,
                            null_v: n
                        })
                        .collect(),
                })
            ),
        (
            any::<u32>(),
            -500f32..500.0,
            prop::collection::vec((-1f32..1.0, 0f32..1.0), 0..=MAX_GYROS)
        )
            .prop_map(|(s, r, g)| Message::Result(ResultMsg {
                sample_seq: s,
                fused_rate_dps: r,
                fused_sigma_dps: 0.5,
                gyros: g
                    .into_iter()
                    .map(|(d, s)| GyroEstimate {
                        drift_dps: d,
                        drift_sigma_dps: s
                    })
                    .collect(),
            })),
        (1u32..100_000).prop_map(|hz| Message::Command(Command::SetRate { hz })),
        Just(Message::Command(Command::RequestInfo)),
        (any::<u32>(), 1u8..5).prop_map(|(s, c)| Message::Ack(Ack {
            command_seq: s,
            command: c,
            status: AckStatus::Busy
        })),
        ("[ -~]{0,64}", any::<u16>()).prop_map(|(t, code)| Message::Status(Status {
            level: Level::Error,
            code,
            text: bounded(&t)
        })),
    ]
}

fn encode_all(msgs: &[Message]) -> Vec<u8> {
    let mut enc = Encoder::new();
    let mut out = Vec::new();
    for m in msgs {
        enc.encode(m, &mut out);
    }
    out
}

fn frames_of(events: Vec<Event>) -> Vec<Message> {
    events
        .into_iter()
        .filter_map(|e| match e {
            Event::Frame(f) => Some(f.message),
            Event::Error(_) => None,
        })
        .collect()
}

proptest! {
    #[test]
    fn round_trip(msgs in prop::collection::vec(arb_message(), 1..20)) {
        let bytes = encode_all(&msgs);
        let (events, c) = decode_all(&bytes);
        prop_assert_eq!(frames_of(events), msgs.clone());
        prop_assert_eq!(c.frames, msgs.len() as u64);
        prop_assert_eq!(c.resyncs + c.seq_gaps + c.duplicates, 0);
    }

    #[test]
    fn any_split_gives_the_same_messages(
        msgs in prop::collection::vec(arb_message(), 1..10),
        cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..20),
    ) {
        let bytes = encode_all(&msgs);
        let (got, _) = decode_in_pieces(&bytes, &cuts);
        prop_assert_eq!(frames_of(got), msgs);
    }

    #[test]
    fn resyncs_after_random_garbage(
        before in prop::collection::vec(arb_message(), 0..5),
        garbage in prop::collection::vec(any::<u8>(), 0..2000),
        after in prop::collection::vec(arb_message(), 1..5),
    ) {
        let mut enc = Encoder::new();
        let mut bytes = Vec::new();
        for m in &before { enc.encode(m, &mut bytes); }
        bytes.extend_from_slice(&garbage);
        // A delimiter ends whatever the garbage left open; then the later frames.
        bytes.push(0);
        for m in &after { enc.encode(m, &mut bytes); }
        let (events, _) = decode_all(&bytes);
        let got = frames_of(events);
        // Every later frame is recovered, in order, at the end (garbage may, with CRC
        // probability 2^-16, decode to something; it can never eat a later frame).
        prop_assert!(got.len() >= after.len());
        prop_assert_eq!(&got[got.len() - after.len()..], &after[..]);
    }

    /// Frames, garbage and runs too long to be a frame, fed in random chunkings: the same
    /// events and the same counts as in one read (read boundaries change nothing).
    #[test]
    fn counts_do_not_depend_on_how_the_bytes_were_read(
        parts in prop::collection::vec(
            prop_oneof![
                arb_message().prop_map(|m| (Some(m), Vec::new())),
                prop::collection::vec(any::<u8>(), 0..100).prop_map(|g| (None, g)),
                (500usize..700).prop_map(|n| (None, vec![0x55; n])),
            ],
            1..12,
        ),
        cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..30),
    ) {
        let mut enc = Encoder::new();
        let mut bytes = Vec::new();
        for (m, g) in &parts {
            match m {
                Some(m) => { enc.encode(m, &mut bytes); }
                None => { bytes.extend_from_slice(g); bytes.push(0); }
            }
        }
        let (whole, c_whole) = decode_all(&bytes);
        let (got, counters) = decode_in_pieces(&bytes, &cuts);
        prop_assert_eq!(counters, c_whole);
        let kinds = |v: &[Event]| v.iter().map(event_json).collect::<Vec<_>>();
        prop_assert_eq!(kinds(&got), kinds(&whole));
    }

    #[test]
    fn never_panics_on_any_bytes(bytes in prop::collection::vec(any::<u8>(), 0..4000)) {
        let (events, c) = decode_all(&bytes);
        prop_assert!(c.bytes == bytes.len() as u64);
        prop_assert!(c.frames as usize <= events.len());
    }
}
