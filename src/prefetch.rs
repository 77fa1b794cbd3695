//! Software prefetch for scattered reads: the sparse update's rows, the training pixels, a
//! segment's corner rows before the gather (a hint only: no effect on results, a no-op off x86-64).

/// How many records (rows, samples) ahead the scattered loops prefetch: the sparse Adam pass, the
/// volume's and the hash grid's gradient scatters (each measured at 8: 16 was no faster).
pub const RECORDS_AHEAD: usize = 8;

/// Ask the CPU to bring the cache line holding `p` into L1 (reading `p` is not required to be valid
/// memory: prefetches never fault).
#[inline(always)]
pub fn prefetch<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `_mm_prefetch` is a hint; it does not dereference `p` architecturally and never faults.
    unsafe {
        core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(p as *const i8);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}
