//! How the process holds memory: glibc's allocator, tuned for streams of large batches.
//!
//! `dfr mine` streams megabyte batches through three threads for minutes. glibc's malloc keeps
//! what its threads free for reuse, and in a long stream the kept memory is fragmented: at the
//! end of mining 1 000 000 objects its arenas held 218 MB of which 42 MB were in use. Both
//! functions here keep the resident memory near the live data. Other platforms and allocators
//! return memory their own way; there the functions do nothing.

/// Bounds glibc's malloc arenas at two (unless `MALLOC_ARENA_MAX` says otherwise). glibc gives
/// threads that allocate at once arenas of their own, up to eight per core, each keeping its
/// thread's peak: on a 20 000-object mining run, 228 MB peak RSS with the default against
/// 174 MB with one arena, at the same speed.
pub fn bound_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if std::env::var_os("MALLOC_ARENA_MAX").is_none() {
        // SAFETY: mallopt only sets an allocator parameter; it is called before any other
        // thread exists.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, 2);
        }
    }
}

/// Hands the allocator's free pages back to the system (glibc's `malloc_trim`): called every
/// few seconds of a long stream, it stops fragmented free memory from piling up.
pub fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free memory to the system; it is thread-safe.
    unsafe {
        libc::malloc_trim(0);
    }
}
