//! How the process's allocator (glibc malloc on Linux) treats large buffers, chosen per
//! command: a streaming run and a training loop want opposite things.

/// The allocator's treatment of large buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AllocatorPolicy {
    /// For long runs (run, evaluate, study, the panel). Frame buffers (images, depth, point
    /// clouds) of tens to hundreds of KB are allocated and freed every frame, interleaved with
    /// small long-lived allocations (per-frame results, the recorder's clock). glibc raises its
    /// mmap threshold after the first such buffer is freed and from then on places them in the
    /// heap, where the small ones pin the freed space: a long run's heap then grows by about a
    /// frame per frame (200 MB after 2,000 frames at 192x64 with under 20 MB in use, measured
    /// with heaptrack and /proc/PID/smaps). A fixed 64 KB threshold keeps every such buffer in
    /// its own mapping, returned to the system when freed.
    Streaming,
    /// For training. Every step allocates and frees the same large tensors (activations,
    /// gradients, im2col columns); in mappings of their own each one costs its page faults
    /// again, and on a multi-threaded process each fault on a page first read as zero flushes
    /// the other cores' TLBs (a quarter of a compact training step, measured with perf). Large
    /// buffers up to 32 MiB stay in the heap and the heap is never trimmed, so a step reuses
    /// the memory of the one before.
    Training,
}

/// Sets the policy; call it before any thread starts (the CLI does, per command). A no-op
/// where the allocator is not glibc's.
pub fn set_allocator_policy(policy: AllocatorPolicy) {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters.
    unsafe {
        match policy {
            AllocatorPolicy::Streaming => {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 64 * 1024);
            }
            AllocatorPolicy::Training => {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 * 1024 * 1024);
                libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
                libc::mallopt(libc::M_TOP_PAD, 64 * 1024 * 1024);
            }
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    let _ = policy;
}
