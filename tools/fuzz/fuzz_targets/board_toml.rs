//! board.toml parsing and applying it to a board: never a panic, errors name the place.
#![no_main]
use gyrobridge::board::{Board, BoardFile};
use gyrobridge::protocol::{BoardInfo, ChannelInfo, Polarity};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("board.toml");
    match BoardFile::parse(path, text) {
        Ok(f) => {
            let info = BoardInfo {
                serial: "FUZZ".into(),
                firmware: [1, 0, 0],
                sample_rate_hz: 1000,
                tick_rate_hz: 1_000_000,
                adc_bits: 24,
                polarity: Polarity::Unipolar,
                has_temperature: true,
                vref_v: 5.0,
                channels: vec![
                    ChannelInfo {
                        scale_factor_mv_per_dps: 4.3759,
                        null_v: 2.5,
                    };
                    3
                ],
            };
            let mut b = Board::from_info(&info);
            let _ = b.apply(&f);
        }
        Err(e) => assert!(e.to_string().starts_with("board.toml"), "{e}"),
    }
});
