//! Reference firmware for a gyro-array board: protocol v1 over UART0 on the protocol crate
//! the bridge uses (`gyrobridge-protocol`), on QEMU's `lm3s6965evb` (Cortex-M3).
//!
//! `app.rs` is the firmware, hardware-free; `board.rs` the seam it needs of a board (ADC,
//! UART, sample timer); `lm3s6965.rs` that seam for QEMU's board. A port is a new board file.

#![no_std]
#![no_main]
#![deny(unsafe_code)]

mod app;
mod board;
mod lm3s6965;

use cortex_m_rt::entry;
use gyrobridge_protocol::ChannelInfo;

/// Gyros on the board.
const N_GYROS: usize = 3;
/// Sample rate at power-up, Hz (the host may set another).
const DEFAULT_RATE_HZ: u32 = 1000;

#[entry]
fn main() -> ! {
    let core = cortex_m::Peripherals::take().expect("core peripherals, taken once");
    let board = lm3s6965::Lm3s6965::new(core.SYST);
    let channel = ChannelInfo {
        scale_factor_mv_per_dps: lm3s6965::SCALE_MV_PER_DPS,
        null_v: lm3s6965::NULL_V,
    };
    app::Firmware::new(board, "QEMU-LM3S6965", &[channel; N_GYROS], DEFAULT_RATE_HZ).run()
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {
        cortex_m::asm::nop();
    }
}
