//! The board-support seam: everything the firmware needs of the hardware, in one trait. A port
//! to another board is one file implementing it (see `lm3s6965.rs`, and the README's porting
//! notes).

/// What the firmware asks of a board.
pub trait Board {
    /// Rate of [`ticks`](Board::ticks), ticks per second (reported in board_info).
    const TICK_RATE_HZ: u32;
    /// Highest sample rate the sample timer can run at, Hz.
    const MAX_SAMPLE_RATE_HZ: u32;
    /// ADC resolution, bits (8 ..= 24).
    const ADC_BITS: u8;
    /// ADC reference voltage, V.
    const VREF_V: f32;

    /// Reads every channel's ADC into `counts` (unipolar counts, 0 .. 2^ADC_BITS) for the
    /// sampling instant `tick` (of [`now_ticks`](Board::now_ticks)).
    fn read_adc(&mut self, tick: u64, counts: &mut [i32]);
    /// Board temperature, 0.01 degC, if the board has a sensor.
    fn temperature_centi_c(&mut self) -> Option<i16>;
    /// Writes all of `bytes` to the host link (blocking until the UART took them).
    fn uart_write(&mut self, bytes: &[u8]);
    /// One received byte, if the UART holds one.
    fn uart_read(&mut self) -> Option<u8>;
    /// The free-running tick counter, ticks since power-up (never wraps). The firmware
    /// schedules its sampling instants on it, so a late pass of the main loop delays a
    /// sample's transmission, never its instant or its number.
    fn now_ticks(&mut self) -> u64;
    /// Waits for something to do (an interrupt: the timer, the UART), or returns at once.
    fn idle(&mut self) {}
}
