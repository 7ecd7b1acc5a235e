//! The UART frame decoder on arbitrary bytes in arbitrary chunks: it must never panic, must
//! count every byte it was given, and must find the same frames however the bytes are split.
#![no_main]
use gyrobridge::protocol::{Decoder, Event};
use libfuzzer_sys::fuzz_target;

fn frames(d: &mut Decoder) -> Vec<String> {
    let mut out = Vec::new();
    while let Some(ev) = d.poll() {
        if let Event::Frame(f) = ev {
            out.push(format!("{f:?}"));
        }
    }
    out
}

fuzz_target!(|data: &[u8]| {
    let Some((&split, bytes)) = data.split_first() else {
        return;
    };
    let mut whole = Decoder::new();
    whole.push(bytes);
    let a = frames(&mut whole);
    let mut chunked = Decoder::new();
    let step = usize::from(split).max(1);
    let mut b = Vec::new();
    for c in bytes.chunks(step) {
        chunked.push(c);
        b.extend(frames(&mut chunked));
    }
    assert_eq!(whole.counters().bytes, bytes.len() as u64);
    assert_eq!(a, b, "frames depend on the chunking");
});
