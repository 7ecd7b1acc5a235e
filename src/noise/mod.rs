//! The gyro noise: its model (`model`: one type, the file `allan --model` writes and every
//! command reads), its generator (`process`: what the simulator and the bootstrap draw), and
//! its identification from records (`allan`, `fit`, `analyse`, `csv`). Pure; imports only
//! `stats` of the crate.

message_error!(
    /// A rate record or noise-model file that cannot be read or used; the message names the
    /// file, line and column or key.
    NoiseError
);

pub mod allan;
pub mod analyse;
pub mod csv;
pub mod curves;
mod fastcsv;
pub mod fit;
pub mod model;
pub mod process;

pub use model::{GyroNoise, NoiseModel, equicorrelation};
pub use process::NoiseState;
