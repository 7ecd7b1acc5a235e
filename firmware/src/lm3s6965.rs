//! Board support for the Stellaris LM3S6965 as QEMU's `lm3s6965evb` models it: UART0 (a
//! PL011) for the host link, SysTick free-running on the 12.5 MHz core clock (QEMU's default
//! system clock for this board) as the tick counter the sampling instants are scheduled on.
//!
//! QEMU models the LM3S6965's ADC without inputs (its model returns an arbitrary counter), so
//! this board's "ADC" is a deterministic test signal computed from the sampling tick: every
//! gyro sees the same triangle-wave rate (+-20 deg/s, 4 s period) plus a constant drift of its
//! own (0.05 deg/s per gyro index + 1) and a small pseudo-random noise, converted to the counts
//! a 24-bit unipolar ADC with a 5 V reference would read from an analog gyro of 4.3759
//! mV/(deg/s) nulled at 2.5 V. A port to a real board reads its ADC here instead.
//!
//! The only `unsafe` of the firmware is here: two volatile accesses to UART0's registers.

use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::exception;

use crate::board::Board;

/// UART0 register block.
const UART0: usize = 0x4000_C000;
const DR: usize = 0x000;
const FR: usize = 0x018;
const LCRH: usize = 0x02C;
const CTL: usize = 0x030;
/// FR: receive FIFO empty.
const FR_RXFE: u32 = 1 << 4;
/// FR: transmit FIFO full.
const FR_TXFF: u32 = 1 << 5;

/// Core clock, Hz (QEMU: the 200 MHz PLL input divided by the reset SYSDIV of 16).
pub const CORE_HZ: u32 = 12_500_000;

/// Factory calibration the test signal is made with (mV per deg/s, V).
pub const SCALE_MV_PER_DPS: f32 = 4.3759;
/// Null voltage of the test signal, V.
pub const NULL_V: f32 = 2.5;

#[allow(unsafe_code)]
fn read(offset: usize) -> u32 {
    // SAFETY: UART0's registers sit at these addresses on the LM3S6965 (and in QEMU's model);
    // aligned 32-bit reads of a device register have no other effect than the device's own.
    unsafe { core::ptr::read_volatile((UART0 + offset) as *const u32) }
}

#[allow(unsafe_code)]
fn write(offset: usize, v: u32) {
    // SAFETY: as in `read`; nothing else in the firmware touches UART0.
    unsafe { core::ptr::write_volatile((UART0 + offset) as *mut u32, v) }
}

/// SysTick's full 24-bit span: free-running, it wraps every 1.34 s at 12.5 MHz; its interrupt
/// counts the wraps, and the current value gives the cycles since.
const SYST_SPAN: u32 = 1 << 24;

/// SysTick wraps since power-up.
static WRAPS: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// Core cycles the main loop waits between its passes: the emulated core would otherwise
/// read the UART's registers back to back, and each read takes QEMU's global lock, which
/// starves QEMU's own thread that feeds the UART from the pseudo-terminal.
const IDLE_CYCLES: u32 = 10_000;

/// The board.
pub struct Lm3s6965 {
    /// Owned, so that nothing else reconfigures it.
    _syst: SYST,
    /// Ticks (core clock cycles) since power-up, as of the last read.
    ticks: u64,
    noise: u32,
}

impl Lm3s6965 {
    /// Takes SysTick (running from here, its interrupt on) and sets UART0 up: 8 data bits, FIFOs on,
    /// receiver and transmitter enabled (the baud rate is the emulated wire's: QEMU ignores
    /// it).
    pub fn new(mut syst: SYST) -> Lm3s6965 {
        write(LCRH, 0x3 << 5 | 1 << 4);
        write(CTL, 1 << 9 | 1 << 8 | 1);
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(SYST_SPAN - 1);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
        Lm3s6965 {
            _syst: syst,
            ticks: 0,
            noise: 0x1234_5678,
        }
    }
}

impl Board for Lm3s6965 {
    const TICK_RATE_HZ: u32 = CORE_HZ;
    const MAX_SAMPLE_RATE_HZ: u32 = 10_000;
    const ADC_BITS: u8 = 24;
    const VREF_V: f32 = 5.0;

    fn read_adc(&mut self, tick: u64, counts: &mut [i32]) {
        // The signal's time from the sampling instant, ms.
        let t_ms = (tick / u64::from(CORE_HZ / 1000)) as u32;
        let phase = (t_ms % 4000) as f32;
        let tri = if phase < 2000.0 {
            phase - 1000.0
        } else {
            3000.0 - phase
        } / 1000.0;
        let full = (1u32 << Self::ADC_BITS) as f32;
        for (i, c) in counts.iter_mut().enumerate() {
            // xorshift32: +-0.02 deg/s of noise.
            self.noise ^= self.noise << 13;
            self.noise ^= self.noise >> 17;
            self.noise ^= self.noise << 5;
            let noise = (self.noise >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
            let rate_dps = 20.0 * tri + 0.05 * (i + 1) as f32 + 0.04 * noise;
            let v = NULL_V + SCALE_MV_PER_DPS * rate_dps / 1000.0;
            *c = (v / Self::VREF_V * full) as i32;
        }
    }

    fn temperature_centi_c(&mut self) -> Option<i16> {
        Some(2500)
    }

    fn uart_write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            while read(FR) & FR_TXFF != 0 {}
            write(DR, u32::from(b));
        }
    }

    fn uart_read(&mut self) -> Option<u8> {
        (read(FR) & FR_RXFE == 0).then(|| read(DR) as u8)
    }

    fn now_ticks(&mut self) -> u64 {
        loop {
            let w = WRAPS.load(Ordering::Relaxed);
            let val = SYST::get_current();
            if WRAPS.load(Ordering::Relaxed) == w {
                let t = u64::from(w) * u64::from(SYST_SPAN) + u64::from(SYST_SPAN - 1 - val);
                // A read between the counter's reload and its interrupt looks one span
                // early: never step back.
                self.ticks = self.ticks.max(t);
                return self.ticks;
            }
        }
    }

    fn idle(&mut self) {
        cortex_m::asm::delay(IDLE_CYCLES);
    }
}
