//! A counting global allocator: live and peak heap bytes, so a structure's
//! reported `memory_bytes()` can be set beside what the heap really holds.
//!
//! On Linux it also asks for transparent huge pages over its big buffers (a scan's block
//! sets, the hash table's slab, a 0.05 m frame's update): first-touch page faults were a
//! sixth of a fresh `rmap insert`'s time, and where THP is left to programs (`madvise`, the
//! mode of many distributions) glibc does not ask by itself.
//!
//! The one counting allocator of the workspace: the `rmap` binary (for `rmap compare`'s
//! heap columns), rmap-eval's tests and this crate's benches register it. It only counts
//! when registered:
//! `#[global_allocator] static ALLOC: rmap_map::CountingAlloc = rmap_map::CountingAlloc;`
//! Without that, [`CountingAlloc::is_active`] is false and compare leaves the
//! heap columns out rather than reporting zeros.
#![allow(unsafe_code)] // `unsafe impl GlobalAlloc` forwarding to `System`, and `madvise`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, AtomicUsize, Ordering};

static LIVE: AtomicIsize = AtomicIsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static CALLS: AtomicUsize = AtomicUsize::new(0);

/// The system allocator, counting the bytes it has handed out and not yet taken back.
#[derive(Debug, Default, Clone, Copy)]
pub struct CountingAlloc;

impl CountingAlloc {
    /// Whether this allocator is the process's global allocator (it has seen an allocation).
    pub fn is_active() -> bool {
        // Force one allocation through whatever allocator is registered.
        let probe = std::hint::black_box(vec![0u8; 16]);
        drop(probe);
        CALLS.load(Ordering::Relaxed) > 0
    }

    /// Live heap bytes now.
    pub fn live() -> usize {
        LIVE.load(Ordering::Relaxed).max(0) as usize
    }

    /// The highest live heap bytes since the last [`CountingAlloc::reset_peak`].
    pub fn peak() -> usize {
        PEAK.load(Ordering::Relaxed)
    }

    /// Start a new peak measurement from the current live bytes.
    pub fn reset_peak() {
        PEAK.store(Self::live(), Ordering::Relaxed);
    }

    fn grew(bytes: usize) {
        CALLS.fetch_add(1, Ordering::Relaxed);
        let now = LIVE.fetch_add(bytes as isize, Ordering::Relaxed) + bytes as isize;
        PEAK.fetch_max(now.max(0) as usize, Ordering::Relaxed);
    }

    fn shrank(bytes: usize) {
        LIVE.fetch_sub(bytes as isize, Ordering::Relaxed);
    }
}

/// Allocations at least this big get transparent huge pages where the kernel leaves that to
/// the program (THP in `madvise` mode).
const HUGE_MIN: usize = 2 << 20;

/// The base page size the advice is aligned to (`madvise` wants a page-aligned start).
const PAGE: usize = 4 << 10;

/// Ask for huge pages over `[p, p + size)`: one fault instead of 512 as a big buffer is first
/// written.
///
/// The advice covers the allocation's pages, not just the whole 2 MiB pages inside it. A big
/// allocation is a mapping of its own (glibc's `mmap` chunks), and advice over part of a
/// mapping splits it in three: `mremap` refuses a range over several mappings (`EFAULT`), so
/// glibc's `realloc` of every advised buffer fell back to allocate, copy and free, holding
/// both copies (a 100-scan drive's hash values: 614 MB peak against 338 MB). Over the whole
/// mapping (its first page holds glibc's header, its last the allocation's end) the mapping
/// stays one, and `realloc` moves it without copying.
#[inline]
fn advise_huge(p: *mut u8, size: usize) {
    #[cfg(target_os = "linux")]
    if size >= HUGE_MIN {
        let start = (p as usize) & !(PAGE - 1);
        let end = (p as usize).saturating_add(size).next_multiple_of(PAGE);
        // The advice is a hint: a kernel without THP refuses it and nothing changes.
        // SAFETY: the range is the pages the allocation just made lies in, all mapped (the
        // allocation's own, or its neighbours' in the same heap); MADV_HUGEPAGE changes how
        // the kernel backs pages, never their contents.
        unsafe { libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE) };
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (p, size);
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged;
// the counters are plain atomics and never touch the memory.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded with the caller's guarantees.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            Self::grew(layout.size());
            advise_huge(p, layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded with the caller's guarantees.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            Self::grew(layout.size());
            advise_huge(p, layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.dealloc(ptr, layout) };
        Self::shrank(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: forwarded with the caller's guarantees.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            Self::shrank(layout.size());
            Self::grew(new_size);
            advise_huge(p, new_size);
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn big_buffers_keep_their_bytes_through_the_huge_page_hint() {
        let a = CountingAlloc;
        let layout = Layout::from_size_align(HUGE_MIN * 3, 64).unwrap();
        // SAFETY: a non-zero layout; every access stays inside the allocation's current size,
        // and it is freed once with the layout of that size.
        unsafe {
            let p = a.alloc(layout);
            assert!(!p.is_null());
            let bytes = std::slice::from_raw_parts_mut(p, layout.size());
            bytes.iter_mut().enumerate().for_each(|(i, b)| *b = (i % 251) as u8);
            let q = a.realloc(p, layout, layout.size() * 2);
            assert!(!q.is_null());
            let grown = std::slice::from_raw_parts(q, layout.size());
            assert!(grown.iter().enumerate().all(|(i, &b)| b == (i % 251) as u8));
            a.dealloc(q, Layout::from_size_align(layout.size() * 2, 64).unwrap());
            let z = a.alloc_zeroed(layout);
            assert!(std::slice::from_raw_parts(z, layout.size()).iter().all(|&b| b == 0));
            a.dealloc(z, layout);
        }
    }

    /// The mapping of `/proc/self/maps` holding address `a`: `(start, end)`.
    #[cfg(target_os = "linux")]
    fn mapping_of(a: usize) -> Option<(usize, usize)> {
        let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
        maps.lines().find_map(|l| {
            let (lo, hi) = l.split_whitespace().next()?.split_once('-')?;
            let (lo, hi) =
                (usize::from_str_radix(lo, 16).ok()?, usize::from_str_radix(hi, 16).ok()?);
            (lo <= a && a < hi).then_some((lo, hi))
        })
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn an_advised_buffer_stays_one_mapping() {
        // Advice over part of a mapping splits it, and `realloc` can then no longer move it
        // without copying (`mremap` fails over several mappings).
        let a = CountingAlloc;
        for size in [HUGE_MIN * 3 + 100, HUGE_MIN * 5 + 4096 * 3 + 8] {
            let layout = Layout::from_size_align(size, 16).unwrap();
            // SAFETY: a non-zero layout, freed once with the same layout.
            unsafe {
                let p = a.alloc(layout);
                assert!(!p.is_null());
                let (lo, hi) = mapping_of(p as usize).unwrap();
                assert!(lo <= p as usize && p as usize + size <= hi, "{size}: {lo:x}-{hi:x}");
                a.dealloc(p, layout);
            }
        }
    }
}
