//! A global allocator that backs large blocks with transparent huge pages.
//!
//! A training step with images allocates activations of up to 500 MB, every step. Where
//! the kernel gives huge pages only on request (`/sys/kernel/mm/transparent_hugepage/enabled`
//! = `madvise`, this machine's), large blocks ask for them (`madvise(MADV_HUGEPAGE)`, as
//! glibc's `glibc.malloc.hugetlb=1` tunable does), so they are faulted in 2 MiB at a time
//! instead of 4 KiB. sd-default at batch 16 with 10 frames, 4 steps: 3.0 M -> 0.58 M page
//! faults, a step 28.5 -> 27.5 s and the first step ~15 s shorter (with glibc's mmap off, as
//! `model::training_device` sets it; with mmap on, huge pages alone took a step from
//! 44-47 s to 31-35 s). Off until [`enable`] is called (training, distillation and their
//! benchmarks).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, Ordering};

/// Blocks from this size up are given huge pages.
const LARGE: usize = 4 << 20;
const HUGE_PAGE: usize = 2 << 20;

static ON: AtomicBool = AtomicBool::new(false);

/// From now on, large blocks ask for huge pages. Takes effect only in a program whose global
/// allocator is [`HugePages`].
pub fn enable() {
    ON.store(true, Ordering::Relaxed);
}

/// The system allocator, asking for huge pages for large blocks once [`enable`] is called.
pub struct HugePages;

/// Asks for huge pages over the whole 2 MiB pages inside `[ptr, ptr + len)`.
fn advise(ptr: *mut u8, len: usize) {
    #[cfg(target_os = "linux")]
    {
        let start = (ptr as usize).next_multiple_of(HUGE_PAGE);
        let end = (ptr as usize + len) / HUGE_PAGE * HUGE_PAGE;
        if end > start {
            // SAFETY: advice on pages of a block this allocator just handed out; it changes
            // how they are backed, not their contents. A refusal (THP off) changes nothing.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (ptr, len);
}

fn large(size: usize) -> bool {
    size >= LARGE && ON.load(Ordering::Relaxed)
}

// SAFETY: every call is passed on to `System` with the caller's layout; `advise` only
// changes how a fresh block's pages are backed.
unsafe impl GlobalAlloc for HugePages {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract, passed on.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() && large(layout.size()) {
            advise(p, layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract, passed on. (Huge pages come zeroed as well.)
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() && large(layout.size()) {
            advise(p, layout.size());
        }
        p
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: the caller's contract, passed on.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() && large(new_size) {
            advise(p, new_size);
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Large blocks come back usable, through every entry point, with their contents kept
    /// across a reallocation.
    #[test]
    fn large_blocks_are_usable() {
        enable();
        let a = HugePages;
        let layout = Layout::from_size_align(LARGE + 12345, 64).unwrap();
        // SAFETY: blocks used within their layouts and freed once.
        unsafe {
            let p = a.alloc(layout);
            assert!(!p.is_null());
            p.write_bytes(7, layout.size());
            let grown = a.realloc(p, layout, 3 * LARGE);
            assert!(!grown.is_null());
            assert_eq!(*grown.add(layout.size() - 1), 7);
            a.dealloc(grown, Layout::from_size_align(3 * LARGE, 64).unwrap());
            let z = a.alloc_zeroed(layout);
            assert!(!z.is_null());
            assert!(std::slice::from_raw_parts(z, layout.size())
                .iter()
                .all(|&b| b == 0));
            a.dealloc(z, layout);
        }
    }
}
