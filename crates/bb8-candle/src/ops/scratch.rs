//! Per-thread reusable work buffers, so that a convolution call costs no allocation, zeroing
//! or page faults for its im2col matrix after the first call on a thread.
//!
//! Each thread keeps at most one buffer per slot and dtype, of the largest chunk it has seen
//! (bounded by `geom::COL_CHUNK_ELEMS` except when a single output row is larger).

use std::cell::Cell;

use candle_core::WithDType;

/// Which buffer: the im2col matrix, the gathered output gradient of the weight gradient, or
/// the direct convolution's padded input band (`direct.rs`; a slot of its own, kept at its
/// largest size and never re-zeroed, as the direct path writes every element it reads).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Slot {
    Col = 0,
    Grad = 1,
    Phased = 2,
}

thread_local! {
    static F32: [Cell<Vec<f32>>; 3] = const { [const { Cell::new(Vec::new()) }; 3] };
    static F64: [Cell<Vec<f64>>; 3] = const { [const { Cell::new(Vec::new()) }; 3] };
}

/// Dtypes with per-thread buffers.
pub(crate) trait Scratch: WithDType {
    /// Takes the thread's buffer for `slot` (empty if taken or never made); contents unspecified.
    fn take(slot: Slot) -> Vec<Self>;
    /// Gives a buffer back for the next call on this thread.
    fn give(slot: Slot, v: Vec<Self>);

    /// A buffer of `len` elements with unspecified (but initialised) contents.
    fn take_len(slot: Slot, len: usize) -> Vec<Self> {
        let mut v = Self::take(slot);
        v.resize(len, Self::from_f64(0.0));
        v
    }
}

impl Scratch for f32 {
    fn take(slot: Slot) -> Vec<Self> {
        F32.with(|s| s[slot as usize].take())
    }

    fn give(slot: Slot, v: Vec<Self>) {
        F32.with(|s| s[slot as usize].set(v));
    }
}

impl Scratch for f64 {
    fn take(slot: Slot) -> Vec<Self> {
        F64.with(|s| s[slot as usize].take())
    }

    fn give(slot: Slot, v: Vec<Self>) {
        F64.with(|s| s[slot as usize].set(v));
    }
}
