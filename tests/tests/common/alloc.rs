//! The counting global allocator of the zero-allocation tests. Each test binary installs it
//! (`#[global_allocator] static A: Counting = Counting;`) and arms it only around the code under
//! test: the counter is per thread (const thread-locals, no lazy initialisation, so the
//! allocator can read them without allocating), so the harness's other threads, and this
//! thread's work outside the window, are not counted. Every allocator call counts: alloc,
//! alloc_zeroed, realloc and dealloc (a free on a hot path is as unwelcome as an allocation).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

pub struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static EVENTS: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    let _ = ARMED.try_with(|a| {
        if a.get() {
            let _ = EVENTS.try_with(|e| e.set(e.get() + 1));
        }
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator; the bookkeeping only
// touches const thread-locals (no allocation, no re-entrancy).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Arms (or disarms) the counter on this thread.
pub fn arm(on: bool) {
    ARMED.with(|a| a.set(on));
}

/// Allocator calls counted on this thread since the last [`reset`].
pub fn events() -> u64 {
    EVENTS.with(|e| e.get())
}

/// Sets this thread's count to 0.
pub fn reset() {
    EVENTS.with(|e| e.set(0));
}

/// Runs `f` with the counter armed on this thread; returns its result and the number of
/// allocator calls it made.
pub fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    reset();
    arm(true);
    let r = f();
    arm(false);
    (r, events())
}
