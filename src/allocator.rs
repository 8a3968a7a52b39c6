//! How the process's allocator treats the large buffers each frame frees.
//!
//! Every frame allocates and frees buffers of megabytes: the k-NN rows, the
//! network's feature planes (the detection head's output alone is 4 MB), the
//! encoded messages. glibc returns a freed block over its mmap threshold
//! (128 KiB, rising with use) to the kernel, and the next frame faults the
//! same pages in again, zeroed. Measured with `lidarflow bench segment` on
//! KITTI 000000, this binary against the one before, interleaved: inference
//! with `sim-range-det-20` 69.8 / 78.3 ms before, 62.0 / 59.7 ms after (the
//! output layout 3.4-3.9 against 1.2-1.3 ms); with `sim-range-20` 64.2 against
//! 59.4 ms. `replay.toml` (`bench pipeline`, three pairs) ran at the same
//! frames/s within the VM's noise (5.31-5.49 before, 5.43-5.53 after), for 8%
//! more peak memory (785 against 724 MB).

/// Keep freed blocks of up to 32 MiB in the heap for the next frame, and do
/// not hand the heap's top back to the kernel. Left as it is where the user
/// tunes glibc's allocator through its environment (`MALLOC_MMAP_THRESHOLD_`,
/// `MALLOC_TRIM_THRESHOLD_`), and on other C libraries.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let tuned = ["MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"]
            .iter()
            .any(|v| std::env::var_os(v).is_some());
        if !tuned {
            // SAFETY: mallopt only sets the allocator's parameters; it is called
            // first thing in `main`, before any other thread exists.
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
                libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            }
        }
    }
}
