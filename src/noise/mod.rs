//! Noise identification: Allan deviation. Pure; imports nothing else of the crate.

message_error!(
    /// A rate record or noise-model file that cannot be read or used; the message names the
    /// file, line and column or key.
    NoiseError
);

pub mod allan;
pub mod analyse;
pub mod csv;
pub mod fit;
pub mod model;
