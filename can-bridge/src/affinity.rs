//! CPU affinity: which CPUs a thread may run on (`sched_setaffinity(2)`).
//!
//! A round trip between the bridge and its clients is a chain of wake-ups:
//! a client's notify wakes the bridge, the bus wakes it again, its notify
//! wakes the client. A wake-up on another CPU than the waker's costs an
//! inter-processor interrupt and, if that CPU was idle, its exit from idle;
//! on a busy host under a VM, the host has to schedule the idle vCPU's
//! thread as well. Placing the bridge and the clients it serves on one CPU
//! (`cpus = [0]` in the configuration, `--cpus 0`, or `taskset -c 0` for
//! another program) turns each of those wake-ups into a context switch on
//! that CPU (measured in the HIL VM: docs/benchmarks.md, "Placement and
//! host load").
//! [`pin_current_thread`] applies such a set to the calling thread; threads it
//! creates afterwards inherit it.

/// The largest CPU number a set can name plus one (glibc's and musl's
/// `CPU_SETSIZE`, the bits of a `cpu_set_t`).
pub const MAX_CPUS: usize = 1024;

/// Why a CPU set could not be applied.
#[derive(Debug, thiserror::Error)]
pub enum AffinityError {
    /// The set named no CPU.
    #[error("the CPU set is empty")]
    Empty,
    /// A CPU number beyond what a `cpu_set_t` holds.
    #[error("CPU {cpu} is out of range (a CPU set holds 0..{MAX_CPUS})")]
    OutOfRange {
        /// The CPU asked for.
        cpu: usize,
    },
    /// The kernel refused the set (`EINVAL`: none of its CPUs is online or
    /// allowed to this process, e.g. by its cgroup's cpuset).
    #[error("sched_setaffinity({cpus:?}): {source}")]
    Os {
        /// The set asked for.
        cpus: Vec<usize>,
        /// The kernel's answer.
        source: std::io::Error,
    },
}

/// Restricts the calling thread to `cpus` (threads it starts later inherit
/// the set).
///
/// # Errors
/// An empty set, a CPU at or beyond [`MAX_CPUS`], or the kernel's refusal.
pub fn pin_current_thread(cpus: &[usize]) -> Result<(), AffinityError> {
    if cpus.is_empty() {
        return Err(AffinityError::Empty);
    }
    // SAFETY: `cpu_set_t` is a plain bit array, valid when zeroed.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &cpu in cpus {
        if cpu >= MAX_CPUS {
            return Err(AffinityError::OutOfRange { cpu });
        }
        // SAFETY: `cpu` is below the set's size, checked above.
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    // SAFETY: `set` is owned by this frame and passed with its size; pid 0
    // is the calling thread.
    if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) } != 0 {
        return Err(AffinityError::Os { cpus: cpus.to_vec(), source: std::io::Error::last_os_error() });
    }
    Ok(())
}

/// The CPUs the calling thread may run on, ascending.
///
/// # Errors
/// The kernel's refusal (`sched_getaffinity(2)`).
pub fn current_thread_cpus() -> std::io::Result<Vec<usize>> {
    // SAFETY: as above; the kernel fills `set`.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: every index is below the set's size.
    Ok((0..MAX_CPUS).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_pinned_to_one_cpu_runs_only_there_and_bad_sets_are_refused() {
        // In a thread of its own: the set must not leak into other tests.
        std::thread::spawn(|| {
            let before = current_thread_cpus().expect("getaffinity");
            let first = *before.first().expect("some CPU is allowed");
            pin_current_thread(&[first]).expect("pin to an allowed CPU");
            assert_eq!(current_thread_cpus().expect("getaffinity"), vec![first]);
            // A thread started now inherits the set.
            let inherited = std::thread::spawn(|| current_thread_cpus().expect("getaffinity")).join().expect("join");
            assert_eq!(inherited, vec![first]);
            pin_current_thread(&before).expect("the original set again");
            assert_eq!(current_thread_cpus().expect("getaffinity"), before);

            assert!(matches!(pin_current_thread(&[]), Err(AffinityError::Empty)));
            assert!(matches!(pin_current_thread(&[MAX_CPUS]), Err(AffinityError::OutOfRange { cpu: MAX_CPUS })));
            // A CPU this machine does not have: the kernel says EINVAL, and
            // the thread keeps its set.
            let missing = MAX_CPUS - 1;
            if !before.contains(&missing) {
                let e = pin_current_thread(&[missing]).expect_err("no such CPU");
                assert!(e.to_string().contains("sched_setaffinity([1023])"), "{e}");
                assert_eq!(current_thread_cpus().expect("getaffinity"), before);
            }
        })
        .join()
        .expect("the test thread");
    }
}
