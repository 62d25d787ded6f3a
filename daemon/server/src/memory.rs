//! The default memory limit of each OCCT worker, when none is configured: a hostile file must
//! not be able to take the machine. Three quarters of the memory this process may use (the
//! smaller of the machine's and its cgroup's limit, as in a container), shared by the workers.

/// Bytes of memory this process may use: `MemTotal` of /proc/meminfo, or the cgroup v2 limit
/// when that is lower; None when neither can be read.
fn available() -> Option<u64> {
    let machine = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|m| mem_total(&m));
    let cgroup = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok());
    match (machine, cgroup) {
        (Some(m), Some(c)) => Some(m.min(c)),
        (m, c) => m.or(c),
    }
}

/// `MemTotal` of a /proc/meminfo text, bytes.
fn mem_total(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The limit for each of `workers` workers out of `available` bytes: three quarters of it
/// shared, never below 512 MiB (a worker needs that much for ordinary files).
fn share(available: u64, workers: usize) -> u64 {
    (available / 4 * 3 / workers.max(1) as u64).max(512 << 20)
}

/// The default per-worker limit on this machine, if its memory can be read.
pub fn default_worker_limit(workers: usize) -> Option<u64> {
    available().map(|a| share(a, workers))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_shares_three_quarters_of_the_memory_and_has_a_floor() {
        let meminfo = "MemTotal:        8048560 kB\nMemFree:          123 kB\n";
        assert_eq!(mem_total(meminfo), Some(8048560 * 1024));
        assert_eq!(mem_total("nothing"), None);
        assert_eq!(share(8 << 30, 2), 3 << 30);
        assert_eq!(share(1 << 30, 8), 512 << 20);
        assert_eq!(share(1 << 30, 0), 768 << 20);
    }
}
