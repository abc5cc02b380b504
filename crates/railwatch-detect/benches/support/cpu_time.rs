//! CPU-time clocks for the timing benches and examples: CPU time is
//! disturbed less than wall time by other processes on a loaded machine.
//! Included by `#[path]` (benches and examples are separate crates); Linux
//! only, `None` elsewhere.

/// Which CPU time [`cpu_seconds`] reads.
#[derive(Clone, Copy)]
#[allow(dead_code)] // each includer uses one of them
pub enum Clock {
    /// All threads of the process.
    Process = 2,
    /// The calling thread only.
    Thread = 3,
}

/// CPU time of `clock` in seconds, `None` where it cannot be read.
pub fn cpu_seconds(clock: Clock) -> Option<f64> {
    #[cfg(target_os = "linux")]
    {
        #[repr(C)]
        struct Timespec {
            tv_sec: i64,
            tv_nsec: i64,
        }
        extern "C" {
            fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
        }
        let mut ts = Timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec for the call.
        if unsafe { clock_gettime(clock as i32, &mut ts) } == 0 {
            return Some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9);
        }
    }
    let _ = clock;
    None
}
