//! Counting a process's heap allocations, so that it can report whether its loop
//! allocated (docs/architecture.md, Allocation).

use std::sync::atomic::{AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// A global allocator that counts allocations (one relaxed atomic add each), so a
/// process can report whether its loop allocated. The executables install it.
pub struct CountingAllocator;

// SAFETY: forwards every call unchanged to the system allocator.
unsafe impl std::alloc::GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.realloc(ptr, layout, new_size) }
    }
}

/// Heap allocations so far, if [`CountingAllocator`] is installed.
pub fn allocations() -> Option<u64> {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    std::hint::black_box(Box::new(0u8));
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    // The probe itself allocated once; count it out.
    (after > before).then(|| {
        ALLOCATIONS.fetch_sub(1, Ordering::Relaxed);
        before
    })
}

/// Counts the allocations of a stretch of code (the loop).
pub struct AllocationWindow(Option<u64>);

impl AllocationWindow {
    pub fn open() -> Self {
        Self(allocations())
    }

    /// Allocations since [`AllocationWindow::open`]; `None` when not counted.
    pub fn close(&self) -> Option<u64> {
        Some(allocations()? - self.0?)
    }
}
