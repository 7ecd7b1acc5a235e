//! gyrobridge: a hardware-in-the-loop acquisition bridge for MEMS gyro arrays.
pub mod protocol;
pub mod board;
pub mod calibrate;
