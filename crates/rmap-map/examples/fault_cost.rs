//! What a first-touch page fault costs on this machine: 64 MiB of fresh anonymous memory
//! written one byte per 4 KiB page, with base pages and with transparent huge pages asked for
//! (`MADV_HUGEPAGE`), the best of 5 rounds each. The figure behind rmap's allocator choices
//! (`alloc.rs`): on the project's VMs a base-page fault costs about ten times what a huge page
//! costs per 4 KiB.
//!
//! `cargo run --release -p rmap-map --example fault_cost` (Linux; elsewhere it says so).
#![allow(unsafe_code)] // mmap, madvise and the raw writes that fault the pages in.

#[cfg(target_os = "linux")]
fn main() {
    const LEN: usize = 64 << 20;
    const PAGE: usize = 4 << 10;
    for huge in [false, true] {
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            // SAFETY: a fresh private anonymous mapping, written only inside its length, and
            // unmapped once.
            unsafe {
                let p = libc::mmap(
                    std::ptr::null_mut(),
                    LEN,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                    -1,
                    0,
                );
                assert!(p != libc::MAP_FAILED, "mmap failed");
                if huge {
                    libc::madvise(p, LEN, libc::MADV_HUGEPAGE);
                }
                let bytes = p.cast::<u8>();
                let t = std::time::Instant::now();
                for i in (0..LEN).step_by(PAGE) {
                    bytes.add(i).write_volatile(1);
                }
                best = best.min(t.elapsed().as_secs_f64());
                libc::munmap(p, LEN);
            }
        }
        println!(
            "{}: {:.2} ms for 64 MiB, {:.0} ns per 4 KiB page",
            if huge { "huge pages (MADV_HUGEPAGE)" } else { "base pages" },
            best * 1e3,
            best * 1e9 / (LEN / PAGE) as f64
        );
    }
}

#[cfg(not(target_os = "linux"))]
fn main() {
    println!("fault_cost: Linux only (it maps memory with mmap and madvise)");
}
