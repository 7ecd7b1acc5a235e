//! The SLCAN line parser and the host side of the SLCAN link (lines -> CAN frames -> protocol
//! messages) on arbitrary bytes: never a panic, every byte counted.
#![no_main]
use gyrobridge::protocol::codec::{CanCodec, CanHost, Codec};
use gyrobridge::protocol::slcan::{SlcanParser, parse_line};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for line in data.split(|&b| b == b'\r') {
        let _ = parse_line(line);
    }
    let mut p = SlcanParser::new();
    for c in data.chunks(7) {
        p.push(c);
        while p.poll().is_some() {}
    }
    let mut host = CanHost::slcan(0x100, Some(6), true);
    host.push(data);
    while let Some(ev) = host.poll_ref() {
        let _ = ev.to_event();
    }
    let _ = host.take_can_log();
    assert_eq!(host.counters().bytes, data.len() as u64);
});
