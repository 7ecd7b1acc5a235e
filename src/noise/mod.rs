//! Noise identification: Allan deviation. Pure; imports nothing else of the crate.

pub mod allan;
pub mod analyse;
pub mod csv;
pub mod fit;
pub mod model;
