//! Counts the process's heap allocations, so that a stage can show that its steady state does not
//! allocate per frame. Install it in a binary with
//! `#[global_allocator] static ALLOC: armpose_stage::CountingAlloc = armpose_stage::CountingAlloc;`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// The system allocator, counting allocations (one relaxed atomic add each).
pub struct CountingAlloc;

// SAFETY: every call is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations so far in this process (0 unless [`CountingAlloc`] is the global allocator).
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// Allocations per frame after a warm-up, for a stage's status line.
#[derive(Debug, Default)]
pub struct AllocMeter {
    warm: Option<(u64, u64)>,
}

/// Frames a stage runs before its allocations per frame are counted.
pub const WARM_UP_FRAMES: u64 = 10;

impl AllocMeter {
    /// Notes that `frames` frames are done; starts counting after the warm-up.
    pub fn frame_done(&mut self, frames: u64) {
        if self.warm.is_none() && frames >= WARM_UP_FRAMES {
            self.warm = Some((frames, allocations()));
        }
    }

    /// Allocations per frame since the warm-up (the whole process, all threads), if counted.
    pub fn per_frame(&self, frames: u64) -> Option<f64> {
        let (f0, a0) = self.warm?;
        (frames > f0).then(|| (allocations() - a0) as f64 / (frames - f0) as f64)
    }
}
