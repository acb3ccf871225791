//! Memory bounds. Every size parameter is checked against an estimate of the memory
//! its work needs *before* anything is allocated ([`check`]), and the large buffers are
//! allocated fallibly ([`try_filled`]), so that no accepted input can abort the process
//! (an allocation failure inside a Python call would abort the interpreter).
//!
//! The limit is half of the physical memory (or of the cgroup's memory limit when that
//! is lower), and never more than the physical memory. `THZCORE_MAX_MEMORY` (bytes, or
//! with a binary suffix `K`, `M`, `G`, `T`: `THZCORE_MAX_MEMORY=4G`) sets another limit.

use std::sync::OnceLock;

use crate::error::{CoreError, Result};

/// The limit used when the physical memory cannot be read (not Linux).
pub const FALLBACK_LIMIT_BYTES: u64 = 8 << 30;
/// The environment variable that overrides the limit.
pub const LIMIT_VARIABLE: &str = "THZCORE_MAX_MEMORY";

fn meminfo_total() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

fn cgroup_limit() -> Option<u64> {
    // cgroup v2, then v1; "max" (no limit) and unreadable files give None.
    ["/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"]
        .iter()
        .find_map(|p| std::fs::read_to_string(p).ok()?.trim().parse::<u64>().ok())
}

/// Parses `123`, `512M`, `4G`, `1.5G` (binary units); None for anything else.
pub fn parse_size(text: &str) -> Option<u64> {
    let t = text.trim();
    let (number, scale) = match t.char_indices().last()? {
        (i, c) if c.is_ascii_alphabetic() => {
            let shift = match c.to_ascii_uppercase() {
                'K' => 10,
                'M' => 20,
                'G' => 30,
                'T' => 40,
                _ => return None,
            };
            (&t[..i], (1u64 << shift) as f64)
        }
        _ => (t, 1.0),
    };
    let v: f64 = number.trim().parse().ok()?;
    let bytes = v * scale;
    (1.0..1.8e19).contains(&bytes).then_some(bytes as u64)
}

/// The memory the machine has: physical memory, capped by the cgroup limit.
pub fn machine_bytes() -> Option<u64> {
    match (meminfo_total(), cgroup_limit()) {
        (Some(m), Some(c)) => Some(m.min(c)),
        (m, c) => m.or(c),
    }
}

/// The memory any one call may ask for, bytes (see the module docs).
pub fn limit_bytes() -> u64 {
    limit().0
}

/// The limit and where it comes from.
fn limit() -> (u64, &'static str) {
    static LIMIT: OnceLock<(u64, &'static str)> = OnceLock::new();
    *LIMIT.get_or_init(|| {
        let machine = machine_bytes();
        let requested = std::env::var(LIMIT_VARIABLE).ok().and_then(|v| parse_size(&v));
        match (requested, machine) {
            (Some(r), Some(m)) if r > m => (m, "the machine's memory; THZCORE_MAX_MEMORY asks for more"),
            (Some(r), _) => (r, "set by THZCORE_MAX_MEMORY"),
            (None, Some(m)) => (m / 2, "half the machine's memory; set THZCORE_MAX_MEMORY to change it"),
            (None, None) => (FALLBACK_LIMIT_BYTES, "the default; set THZCORE_MAX_MEMORY to change it"),
        }
    })
}

/// `bytes` in a short human form: `74.5 GiB`.
pub fn human(bytes: f64) -> String {
    const UNITS: [&str; 6] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = bytes.max(0.0);
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{v:.0} {}", UNITS[0])
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

/// Refuses work whose estimated memory `bytes` is above [`limit_bytes`], naming the
/// parameter `field` (with its `value`) that asked for it.
pub fn check(field: &str, value: impl std::fmt::Display, bytes: f64) -> Result<()> {
    let (limit, source) = limit();
    if bytes.is_finite() && bytes <= limit as f64 {
        return Ok(());
    }
    Err(CoreError::TooLarge {
        field: field.to_string(),
        value: value.to_string(),
        requested: human(bytes),
        limit: format!("{} ({source})", human(limit as f64)),
    })
}

/// A vector of `n` copies of `fill`, allocated fallibly: an allocation failure is
/// `CoreError::OutOfMemory` instead of an abort.
pub fn try_filled<T: Clone>(field: &str, n: usize, fill: T) -> Result<Vec<T>> {
    let mut v = try_with_capacity(field, n)?;
    v.resize(n, fill);
    Ok(v)
}

/// An empty vector with room for `n` elements, allocated fallibly.
pub fn try_with_capacity<T>(field: &str, n: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| CoreError::OutOfMemory {
        field: field.to_string(),
        requested: human(n as f64 * std::mem::size_of::<T>() as f64),
    })?;
    Ok(v)
}

/// Working memory of one outage job with `m` links, bytes (an upper estimate): its
/// `LinkSet` (the paper angles are `m x m`), the topology, counts and the result.
pub fn job_bytes(m: usize) -> f64 {
    let m = m as f64;
    8.0 * (4.0 * m * m + 48.0 * m) + 1024.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_binary_suffixes() {
        assert_eq!(parse_size("4096"), Some(4096));
        assert_eq!(parse_size("4K"), Some(4096));
        assert_eq!(parse_size(" 2g "), Some(2 << 30));
        assert_eq!(parse_size("1.5M"), Some(3 << 19));
        for bad in ["", "G", "-1G", "0", "1X", "nan", "1e30T"] {
            assert_eq!(parse_size(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn limit_is_positive_and_within_the_machine() {
        let l = limit_bytes();
        assert!(l > 0);
        if let Some(m) = machine_bytes() {
            assert!(l <= m);
        }
    }

    #[test]
    fn over_the_limit_names_the_field_and_the_limit() {
        let e = check("samples", 7, 1e30).unwrap_err().to_string();
        assert!(e.contains("samples = 7") && e.contains(&human(limit_bytes() as f64)), "{e}");
        assert!(check("samples", 7, f64::NAN).is_err());
        check("samples", 7, 1024.0).unwrap();
    }

    #[test]
    fn an_impossible_allocation_is_an_error_not_an_abort() {
        let e = try_filled::<u64>("x", usize::MAX / 4, 0).unwrap_err();
        assert!(matches!(e, CoreError::OutOfMemory { .. }), "{e}");
    }

    #[test]
    fn human_sizes() {
        assert_eq!(human(512.0), "512 B");
        assert_eq!(human(74.5 * (1u64 << 30) as f64), "74.5 GiB");
    }
}
