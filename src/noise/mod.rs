//! Noise identification: Allan deviation. Pure; imports nothing else of the crate.

pub mod allan;
pub mod model;
