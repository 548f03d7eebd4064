//! CLOCK_MONOTONIC in nanoseconds, shared by every process on the host, and absolute
//! sleeps on it (`clock_nanosleep(TIMER_ABSTIME)`).

/// Now, ns on CLOCK_MONOTONIC.
#[inline]
pub fn now_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// The clock `id`, ns; `id` must be a clock that always exists on Linux.
#[inline]
fn clock_ns(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the callers pass only clocks that
    // always exist on Linux (CLOCK_MONOTONIC, CLOCK_THREAD_CPUTIME_ID), so the call
    // cannot fail.
    #[allow(unsafe_code)]
    unsafe {
        libc::clock_gettime(id, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (returns at once if
/// it has passed). Interrupted sleeps are resumed.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; with TIMER_ABSTIME the remainder pointer
        // may be null.
        #[allow(unsafe_code)]
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// CPU time of the calling thread, ns (CLOCK_THREAD_CPUTIME_ID): what one case of
/// an evaluation cost on the thread that ran it.
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_and_sleeps_until_the_deadline() {
        let a = now_ns();
        let deadline = a + 2_000_000;
        sleep_until_ns(deadline);
        let b = now_ns();
        assert!(b >= deadline, "woke {} ns early", deadline - b);
        sleep_until_ns(a); // past deadline: returns at once
        assert!(now_ns() >= b);
    }
}
