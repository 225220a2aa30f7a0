//! Process CPU time and peak memory, for per-stage profiles that stay meaningful on a busy
//! machine (wall-clock time there depends on the other processes; CPU time much less).

use std::time::Duration;

/// User + system CPU time of this process so far (all threads), from `/proc/self/stat`.
pub fn process_cpu_time() -> Option<Duration> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = s.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}

/// The `key:  N kB` line of a `/proc` file, in bytes.
fn proc_kb(path: &str, key: &str) -> Option<u64> {
    let s = std::fs::read_to_string(path).ok()?;
    let line = s.lines().find(|l| l.starts_with(key))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Peak resident set size of this process (`VmHWM`), in bytes.
pub fn peak_rss_bytes() -> Option<u64> {
    proc_kb("/proc/self/status", "VmHWM:")
}

/// Current resident set size (`VmRSS`), in bytes.
pub fn rss_bytes() -> Option<u64> {
    proc_kb("/proc/self/status", "VmRSS:")
}

#[cfg(test)]
mod tests {
    #[test]
    fn proc_readings_exist_on_linux() {
        assert!(super::process_cpu_time().is_some());
        assert!(super::peak_rss_bytes().unwrap_or(0) >= super::rss_bytes().unwrap_or(0) / 2);
    }
}
