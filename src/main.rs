use std::process::ExitCode;

fn main() -> ExitCode {
    match cnerf::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// mimalloc keeps large per-step buffers in the process instead of returning them to the kernel
/// (glibc's mmap/munmap churn showed up as ~15% page-fault and TLB time in training profiles).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
