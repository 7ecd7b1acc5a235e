//! The rate-CSV reader (input of `allan`): never a panic; errors name the file.
#![no_main]
use gyrobridge::noise::csv::parse;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match parse(Path::new("rates.csv"), text) {
        Ok(r) => {
            assert_eq!(r.channels.len(), r.names.len());
            assert!(r.dt_s > 0.0 && r.dt_s.is_finite(), "dt {}", r.dt_s);
        }
        Err(e) => assert!(e.starts_with("rates.csv"), "{e}"),
    }
});
