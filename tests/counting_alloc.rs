//! A global allocator that counts the heap operations of one thread while it
//! measures, and forwards everything to [`System`].
//!
//! The count is per thread: a thread-local flag turns counting on, so the
//! test harness's own threads (and other tests running in parallel) are not
//! counted. Allocations, zeroed allocations, reallocations and frees are all
//! counted: code that claims to need no heap does none of them.
//!
//! This is the workspace's one `unsafe impl` outside an mmap loader:
//! [`GlobalAlloc`] is an unsafe trait.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// [`System`], counting the calls made on a measuring thread.
pub struct CountingAlloc;

thread_local! {
    // Const-initialised `Cell`s of `Copy` types have no destructor, so using
    // them never registers a TLS destructor or allocates: safe to touch from
    // inside the allocator.
    static MEASURING: Cell<bool> = const { Cell::new(false) };
    static HEAP_OPS: Cell<u64> = const { Cell::new(0) };
}

/// Counts one heap operation if this thread is measuring. During thread
/// teardown the thread-locals may be gone; nothing is counted then.
fn record() {
    let measuring = MEASURING.try_with(Cell::get).unwrap_or(false);
    if measuring {
        let _ = HEAP_OPS.try_with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: every method forwards its arguments unchanged to `System`, which
// upholds the `GlobalAlloc` contract; `record` only touches thread-local
// `Cell`s and never allocates, so it cannot re-enter the allocator.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        record();
        // SAFETY: the caller's guarantees on `layout` are passed on as-is.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        record();
        // SAFETY: as in `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        record();
        // SAFETY: `ptr` was returned by this allocator, i.e. by `System`, with
        // this `layout` (the caller's guarantee).
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        record();
        // SAFETY: as in `dealloc` for `ptr` and `layout`; `new_size` is
        // checked by the caller.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Runs `f` on this thread and returns its result with the number of heap
/// operations (alloc, alloc_zeroed, realloc, dealloc) it made on this thread.
///
/// Not reentrant: `f` must not call `heap_ops` itself.
pub fn heap_ops<R>(f: impl FnOnce() -> R) -> (R, u64) {
    HEAP_OPS.with(|n| n.set(0));
    MEASURING.with(|m| m.set(true));
    let out = f();
    MEASURING.with(|m| m.set(false));
    (out, HEAP_OPS.with(Cell::get))
}
