//! Where encoders write: any growable byte buffer, owned by the caller.

/// A byte buffer an encoder appends to: `heapless::Vec<u8, N>` (no allocation: it panics when
/// full, so size it for the frames it takes, [`MAX_ENCODED`](crate::MAX_ENCODED) + 1 bytes a
/// UART frame) or, with the `std` feature, `Vec<u8>`.
pub trait ByteBuf {
    /// Bytes held.
    fn len(&self) -> usize;
    /// True when it holds no byte.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Appends one byte.
    fn push(&mut self, b: u8);
    /// Appends bytes.
    fn extend_from_slice(&mut self, bytes: &[u8]);
    /// Overwrites the byte at `at` (< `len()`).
    fn set(&mut self, at: usize, b: u8);
    /// Drops every byte.
    fn clear(&mut self);
    /// The bytes held.
    fn as_bytes(&self) -> &[u8];
}

#[cfg(any(feature = "std", test))]
impl ByteBuf for Vec<u8> {
    #[inline(always)]
    fn len(&self) -> usize {
        Vec::len(self)
    }
    #[inline(always)]
    fn push(&mut self, b: u8) {
        Vec::push(self, b)
    }
    #[inline(always)]
    fn extend_from_slice(&mut self, bytes: &[u8]) {
        Vec::extend_from_slice(self, bytes)
    }
    #[inline(always)]
    fn set(&mut self, at: usize, b: u8) {
        self[at] = b;
    }
    #[inline(always)]
    fn clear(&mut self) {
        Vec::clear(self)
    }
    #[inline(always)]
    fn as_bytes(&self) -> &[u8] {
        self
    }
}

impl<const N: usize> ByteBuf for heapless::Vec<u8, N> {
    #[inline(always)]
    fn len(&self) -> usize {
        self.as_slice().len()
    }
    #[inline(always)]
    fn push(&mut self, b: u8) {
        heapless::Vec::push(self, b).expect("ByteBuf: heapless::Vec full")
    }
    #[inline(always)]
    fn extend_from_slice(&mut self, bytes: &[u8]) {
        heapless::Vec::extend_from_slice(self, bytes).expect("ByteBuf: heapless::Vec full")
    }
    #[inline(always)]
    fn set(&mut self, at: usize, b: u8) {
        self[at] = b;
    }
    #[inline(always)]
    fn clear(&mut self) {
        heapless::Vec::clear(self)
    }
    #[inline(always)]
    fn as_bytes(&self) -> &[u8] {
        self
    }
}
