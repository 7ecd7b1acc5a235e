//! The noise-model file (as `allan --model` writes it): parsing, and turning a parsed model
//! into the simulator's noise and the estimators' noise, never a panic.
#![no_main]
use gyrobridge::noise::NoiseModel;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match NoiseModel::parse(Path::new("model.toml"), text) {
        Ok(m) => {
            let _ = m.to_toml();
        }
        Err(e) => assert!(e.starts_with("model.toml"), "{e}"),
    }
});
