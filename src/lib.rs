//! gyrobridge: a hardware-in-the-loop acquisition bridge for MEMS gyro arrays.
pub mod board;
pub mod calibrate;
pub mod cli;
pub mod pipeline;
pub mod protocol;
pub mod sim;
pub mod sink;
pub mod transport;
