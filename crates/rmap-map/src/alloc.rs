//! A counting global allocator: live and peak heap bytes, so a structure's
//! reported `memory_bytes()` can be set beside what the heap really holds.
//!
//! On Linux it also gives big buffers (a scan's block sets, the hash table's slab, a 0.05 m
//! frame's update) mappings of their own on huge page boundaries, with transparent huge
//! pages asked for: first-touch page faults were a sixth of a fresh `rmap insert`'s time,
//! where THP is left to programs (`madvise`, the mode of many distributions) glibc does not
//! ask by itself, and its mappings start anywhere.
//!
//! The one counting allocator of the workspace: the `rmap` binary (for `rmap compare`'s
//! heap columns), rmap-eval's tests and this crate's benches register it. It only counts
//! when registered:
//! `#[global_allocator] static ALLOC: rmap_map::CountingAlloc = rmap_map::CountingAlloc;`
//! Without that, [`CountingAlloc::is_active`] is false and compare leaves the
//! heap columns out rather than reporting zeros.
#![allow(unsafe_code)] // `unsafe impl GlobalAlloc`: `System`, and big buffers mapped by hand (`mmap`, `mremap`).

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

/// Allocations at least this big are mappings of their own ([`big`]): smaller ones hold no
/// whole huge page.
const HUGE_MIN: usize = 2 << 20;

/// The base page size: big buffers are mappings of whole pages.
const PAGE: usize = 4 << 10;

/// The huge page size on x86-64 and aarch64 with 4 KiB base pages.
#[cfg_attr(not(target_os = "linux"), allow(dead_code))]
const HUGE: usize = 2 << 20;

/// Whether an allocation of `layout` is a mapping of its own, started on a huge page
/// boundary ([`big`]): big ones whose alignment a page gives.
#[inline]
fn is_big(size: usize, align: usize) -> bool {
    cfg!(target_os = "linux") && size >= HUGE_MIN && align <= PAGE
}

/// The mapping of a big allocation: `size` rounded up to whole base pages. (Rounding up to a
/// whole huge page as well took 660 faults off a KITTI frame's update list and values, and
/// added 0.7 MB to the peak memory, the closer of the two targets: not done.)
#[cfg_attr(not(target_os = "linux"), allow(dead_code))]
#[inline]
fn mapped_len(size: usize) -> usize {
    size.next_multiple_of(PAGE)
}

/// Big buffers as mappings of their own, each starting on a huge page boundary with
/// transparent huge pages asked for (THP in `madvise` mode, the mode of many distributions,
/// leaves that to programs; glibc does not ask).
///
/// glibc's own mappings start wherever the kernel puts them, so the first up to 2 MiB of a
/// buffer, often all that a scan's block set touches, got base pages: a KITTI frame's
/// `rmap insert` took 3,900 page faults, a sixth of its time. Starting on a boundary, every
/// whole 2 MiB of a buffer is one fault. The mapping is no longer than the buffer (rounded to
/// a base page): its last part short of a huge page keeps base pages, so a buffer takes no
/// more memory than it touches. Growth moves the pages (`mremap`) to a new boundary-aligned
/// place without copying them.
#[cfg(target_os = "linux")]
mod big {
    use super::{HUGE, mapped_len};

    /// A fresh, zeroed mapping of `len` bytes (a multiple of the page) at a huge page
    /// boundary, or null.
    fn reserve(len: usize) -> *mut u8 {
        let Some(over) = len.checked_add(HUGE) else { return std::ptr::null_mut() };
        // SAFETY: a fresh anonymous mapping; it touches no existing memory.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                over,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return std::ptr::null_mut();
        }
        let start = p as usize;
        let aligned = start.next_multiple_of(HUGE);
        // SAFETY: both ranges lie inside the mapping just made and are page-aligned; what
        // stays is `[aligned, aligned + len)`.
        unsafe {
            if aligned > start {
                libc::munmap(p, aligned - start);
            }
            let tail = start + over - (aligned + len);
            if tail > 0 {
                libc::munmap((aligned + len) as *mut libc::c_void, tail);
            }
            // The advice is a hint: a kernel without THP refuses it and nothing changes.
            libc::madvise(aligned as *mut libc::c_void, len, libc::MADV_HUGEPAGE);
        }
        aligned as *mut u8
    }

    /// A big buffer of `size` bytes, or null.
    pub(super) fn alloc(size: usize) -> *mut u8 {
        reserve(mapped_len(size))
    }

    /// Free the big buffer `p` of `size` bytes.
    ///
    /// # Safety
    /// `p` came from [`alloc`] or [`realloc`] with `size`.
    pub(super) unsafe fn dealloc(p: *mut u8, size: usize) {
        // SAFETY: the buffer is the whole mapping `[p, p + mapped_len(size))`.
        unsafe { libc::munmap(p.cast(), mapped_len(size)) };
    }

    /// Grow or shrink the big buffer `p` of `old` bytes to `new` (both big), its pages moved,
    /// not copied; null (and `p` untouched) when there is no memory for it.
    ///
    /// # Safety
    /// `p` came from [`alloc`] or [`realloc`] with `old`.
    pub(super) unsafe fn realloc(p: *mut u8, old: usize, new: usize) -> *mut u8 {
        let (old_len, new_len) = (mapped_len(old), mapped_len(new));
        if new_len <= old_len {
            if new_len < old_len {
                // SAFETY: the end of the buffer's own mapping, page-aligned.
                unsafe { libc::munmap(p.add(new_len).cast(), old_len - new_len) };
            }
            return p;
        }
        // A place for the grown buffer at a huge page boundary, then the pages moved there
        // (MREMAP_FIXED replaces the reserved mapping).
        let to = reserve(new_len);
        if to.is_null() {
            return to;
        }
        // SAFETY: `p` is the buffer's `old_len` bytes and `to` a mapping of ours of `new_len`,
        // which the move replaces. Should the kernel refuse the move, the bytes are copied to
        // `to` instead and `p` is freed.
        unsafe {
            let moved = libc::mremap(
                p.cast(),
                old_len,
                new_len,
                libc::MREMAP_MAYMOVE | libc::MREMAP_FIXED,
                to.cast::<libc::c_void>(),
            );
            if moved == libc::MAP_FAILED {
                std::ptr::copy_nonoverlapping(p, to, old);
                libc::munmap(p.cast(), old_len);
                return to;
            }
            libc::madvise(moved, new_len, libc::MADV_HUGEPAGE);
            moved.cast()
        }
    }
}

/// Stand-ins where big buffers are the system allocator's (never called: `is_big` is false).
#[cfg(not(target_os = "linux"))]
mod big {
    pub(super) fn alloc(_: usize) -> *mut u8 {
        std::ptr::null_mut()
    }
    pub(super) unsafe fn dealloc(_: *mut u8, _: usize) {}
    pub(super) unsafe fn realloc(_: *mut u8, _: usize, _: usize) -> *mut u8 {
        std::ptr::null_mut()
    }
}

/// Give glibc's main heap (the `brk` arena, where one thread's small allocations go)
/// transparent huge pages from now on, for a program whose memory is many small buffers: the
/// octree's bricks (a KITTI frame's one-thread octree took 15,400 page faults at 4 KiB, the
/// 3DTK scans' 8,800; on this project's VMs a fault costs 2.5-4.1 us, a huge page 0.3-0.4 us
/// per 4 KiB: the `fault_cost` example).
///
/// The heap then grows 16 MiB at a time (`M_TOP_PAD`) and each growth is advised as it comes,
/// which is what glibc's own `glibc.malloc.hugetlb=1` tunable does, without having to be set
/// in the environment before the program starts. It is a choice, not the default: the heap's
/// partly used huge pages cost memory (a KITTI frame's hash map, 4.4 MB more peak RSS for
/// 600 fewer faults). Other threads' heaps (glibc's arenas) keep base pages. It only acts
/// when [`CountingAlloc`] is the global allocator, and only on Linux with glibc.
pub fn prefer_huge_heap_pages() {
    // A program with an allocator of its own keeps glibc's policy as it set it.
    if CountingAlloc::is_active() {
        heap::set_up();
    }
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
mod heap {
    use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

    /// How far the heap has been advised (its end then); 0 until [`set_up`].
    static ADVISED: AtomicUsize = AtomicUsize::new(0);
    /// How much glibc grows the heap by beyond a request.
    const TOP_PAD: i32 = 16 << 20;

    /// After a small allocation: advise what the heap grew by since the last one.
    #[inline]
    pub(super) fn after_alloc() {
        let advised = ADVISED.load(Relaxed);
        if advised == 0 {
            return;
        }
        // SAFETY: `sbrk(0)` only reads the current break.
        let brk = unsafe { libc::sbrk(0) } as usize;
        if brk != advised {
            grew(advised, brk);
        }
    }

    pub(super) fn set_up() {
        if ADVISED.load(Relaxed) != 0 {
            return;
        }
        // SAFETY: mallopt changes glibc's heap policy, never memory in use; `sbrk(0)` reads
        // the break.
        unsafe {
            libc::mallopt(libc::M_TOP_PAD, TOP_PAD);
            ADVISED.store(libc::sbrk(0) as usize, Relaxed);
        }
    }

    #[cold]
    fn grew(advised: usize, brk: usize) {
        ADVISED.store(brk, Relaxed);
        if brk > advised {
            // SAFETY: `[advised, brk)` is the heap's growth, mapped (the break moves by whole
            // pages); MADV_HUGEPAGE changes how the kernel backs pages, never their contents.
            // A kernel without THP refuses it and nothing changes.
            unsafe {
                let start = advised & !(super::PAGE - 1);
                libc::madvise(start as *mut libc::c_void, brk - start, libc::MADV_HUGEPAGE);
            }
        }
    }
}

/// Where the main heap is not glibc's: nothing to advise.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
mod heap {
    #[inline]
    pub(super) fn after_alloc() {}
    pub(super) fn set_up() {}
}

// SAFETY: small allocations forward to `System` with the caller's arguments unchanged; big
// ones (`is_big`, decided by size and alignment alone, so the same for a buffer's alloc,
// realloc and dealloc) are page-aligned mappings of their own, at least as aligned as asked.
// The counters are plain atomics and never touch the memory.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = if is_big(layout.size(), layout.align()) {
            big::alloc(layout.size())
        } else {
            // SAFETY: forwarded with the caller's guarantees.
            let p = unsafe { System.alloc(layout) };
            heap::after_alloc();
            p
        };
        if !p.is_null() {
            Self::grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = if is_big(layout.size(), layout.align()) {
            // A fresh mapping is zeroed.
            big::alloc(layout.size())
        } else {
            // SAFETY: forwarded with the caller's guarantees.
            let p = unsafe { System.alloc_zeroed(layout) };
            heap::after_alloc();
            p
        };
        if !p.is_null() {
            Self::grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if is_big(layout.size(), layout.align()) {
            // SAFETY: a big buffer of this size came from `big`.
            unsafe { big::dealloc(ptr, layout.size()) };
        } else {
            // SAFETY: forwarded with the caller's guarantees.
            unsafe { System.dealloc(ptr, layout) };
        }
        Self::shrank(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let align = layout.align();
        let p = match (is_big(layout.size(), align), is_big(new_size, align)) {
            // SAFETY: a big buffer of the old size came from `big`.
            (true, true) => unsafe { big::realloc(ptr, layout.size(), new_size) },
            (false, false) => {
                // SAFETY: forwarded with the caller's guarantees.
                let p = unsafe { System.realloc(ptr, layout, new_size) };
                heap::after_alloc();
                p
            }
            // Across the line: a new buffer of the other kind, the bytes both hold copied.
            (was_big, _) => {
                // SAFETY: `new_size` is non-zero with the caller's alignment (the caller's
                // guarantees); the old buffer is freed as it was made, after the copy.
                unsafe {
                    let new = Layout::from_size_align_unchecked(new_size, align);
                    let q = if was_big { System.alloc(new) } else { big::alloc(new_size) };
                    if !q.is_null() {
                        std::ptr::copy_nonoverlapping(ptr, q, layout.size().min(new_size));
                        if was_big {
                            big::dealloc(ptr, layout.size());
                        } else {
                            System.dealloc(ptr, layout);
                        }
                    }
                    q
                }
            }
        };
        if !p.is_null() {
            Self::shrank(layout.size());
            Self::grew(new_size);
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

    #[test]
    #[cfg(target_os = "linux")]
    fn big_buffers_start_on_huge_pages_and_move_without_losing_bytes() {
        let a = CountingAlloc;
        let fill = |p: *mut u8, n: usize| {
            // SAFETY: `p` holds at least `n` bytes (the callers' allocations).
            let b = unsafe { std::slice::from_raw_parts_mut(p, n) };
            b.iter_mut().enumerate().for_each(|(i, b)| *b = (i % 253) as u8);
        };
        let same = |p: *const u8, n: usize| {
            // SAFETY: as above.
            let b = unsafe { std::slice::from_raw_parts(p, n) };
            b.iter().enumerate().all(|(i, &b)| b == (i % 253) as u8)
        };
        let big = HUGE_MIN + 12_345;
        // SAFETY: non-zero layouts; every access stays inside the allocation's current size,
        // and each buffer is freed once with the layout of its last size.
        unsafe {
            let l = Layout::from_size_align(big, 64).unwrap();
            let p = a.alloc(l);
            assert!(!p.is_null());
            assert_eq!(p as usize % HUGE, 0);
            fill(p, big);
            // Grown: moved to a new boundary, bytes kept; shrunk in place.
            let q = a.realloc(p, l, 3 * big);
            assert!(!q.is_null() && (q as usize).is_multiple_of(HUGE) && same(q, big));
            let r = a.realloc(q, Layout::from_size_align(3 * big, 64).unwrap(), big + 1);
            assert!(r == q && same(r, big));
            // Across the line both ways.
            let small = a.realloc(r, Layout::from_size_align(big + 1, 64).unwrap(), 1000);
            assert!(!small.is_null() && same(small, 1000));
            let back = a.realloc(small, Layout::from_size_align(1000, 64).unwrap(), big);
            assert!(!back.is_null() && (back as usize).is_multiple_of(HUGE) && same(back, 1000));
            a.dealloc(back, l);
            // A page-aligned buffer asked for more alignment than a page goes to the system.
            let wide = Layout::from_size_align(big, 2 * PAGE).unwrap();
            let w = a.alloc_zeroed(wide);
            assert!(!w.is_null() && (w as usize).is_multiple_of(2 * PAGE));
            assert!(std::slice::from_raw_parts(w, big).iter().all(|&b| b == 0));
            a.dealloc(w, wide);
        }
    }

    #[test]
    fn small_buffers_keep_their_bytes_once_the_heap_prefers_huge_pages() {
        // Not the global allocator here, so `prefer_huge_heap_pages` would leave glibc alone:
        // the policy itself is set up.
        heap::set_up();
        heap::set_up(); // a second call changes nothing
        let a = CountingAlloc;
        let layout = Layout::from_size_align(24 << 10, 8).unwrap();
        // SAFETY: non-zero layouts; each buffer is written and read within its size and
        // freed once with its layout.
        unsafe {
            let bufs: Vec<*mut u8> = (0..400).map(|_| a.alloc(layout)).collect();
            for (i, &p) in bufs.iter().enumerate() {
                assert!(!p.is_null());
                std::ptr::write_bytes(p, i as u8, layout.size());
            }
            for (i, &p) in bufs.iter().enumerate() {
                assert!(std::slice::from_raw_parts(p, layout.size()).iter().all(|&b| b == i as u8));
                a.dealloc(p, layout);
            }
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
