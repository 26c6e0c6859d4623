//! Real-time scheduling for the threads of the 500 Hz loop. On a 2-core machine shared with
//! training, a normal-priority thread that wakes for its 2 ms cycle can wait a scheduler slice
//! (milliseconds) for a core; under `SCHED_FIFO` it preempts the normal threads at once. This is
//! what UR's own clients do (SDU's `ur_rtde` runs its control thread at FIFO priority). It needs
//! the privilege (root, `CAP_SYS_NICE` or an `rtprio` limit); without it the loop runs at normal
//! priority and the caller says so. The kernel's RT throttling (95 % of each second by default)
//! keeps a runaway FIFO thread from freezing the machine.

/// FIFO priorities (1–99) of calm's time-critical threads: the served twin's controller loop
/// above its RTDE connections, both above the deploy loop.
pub const CONTROLLER_PRIORITY: i32 = 60;
pub const SERVER_PRIORITY: i32 = 55;
pub const CLIENT_PRIORITY: i32 = 50;

/// The calling thread runs under `SCHED_FIFO` while this lives; dropping it restores the
/// thread's previous policy.
pub struct RealtimeGuard {
    #[cfg(target_os = "linux")]
    previous: (libc::c_int, libc::sched_param),
}

/// Put the calling thread under `SCHED_FIFO` at `priority`, or say why not.
#[cfg(target_os = "linux")]
pub fn realtime(priority: i32) -> Result<RealtimeGuard, std::io::Error> {
    // SAFETY: sched_getscheduler/sched_getparam/sched_setscheduler with pid 0 act on the calling
    // thread only; `param` is a valid, initialised sched_param that outlives the calls.
    unsafe {
        let policy = libc::sched_getscheduler(0);
        if policy < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let mut old: libc::sched_param = std::mem::zeroed();
        if libc::sched_getparam(0, &mut old) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        let param = libc::sched_param {
            sched_priority: priority.clamp(1, 99),
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(RealtimeGuard {
            previous: (policy, old),
        })
    }
}

/// Put the calling thread under `SCHED_FIFO` at `priority`, or say why not.
#[cfg(not(target_os = "linux"))]
pub fn realtime(_priority: i32) -> Result<RealtimeGuard, std::io::Error> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "real-time scheduling is implemented for Linux only",
    ))
}

impl Drop for RealtimeGuard {
    fn drop(&mut self) {
        #[cfg(target_os = "linux")]
        // SAFETY: restores the calling thread's own policy with the parameter read from it.
        unsafe {
            let (policy, param) = self.previous;
            let _ = libc::sched_setscheduler(0, policy, &param);
        }
    }
}
