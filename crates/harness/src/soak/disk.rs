//! The soak's disk budget: `--max-disk`, or a default scaled to the duration so
//! that the obvious command keeps the recording at full rate for the whole soak,
//! within the free space of the output folder's file system.

use super::*;

/// Bytes a second of soak the default budget allows in realtime: a 10 kHz run
/// writes 1.6-1.9 MB/s (zstd level 1; 6.84 GB in a 1 h soak of `pid.py`), and the
/// full rate may use 70 % of the budget.
pub const REALTIME_BYTES_PER_S: f64 = 3e6;
/// Bytes a second of soak the default budget allows in lockstep: this machine
/// runs lockstep at about 7.4 times real time and writes 11.7 MB/s (18.97 GB in
/// 27 min), and a faster host writes more.
pub const LOCKSTEP_BYTES_PER_S: f64 = 20e6;
/// The smallest default budget.
pub const MIN_DEFAULT_BYTES: u64 = 5_000_000_000;
/// The share of the free space a default budget may take.
pub const FREE_SHARE: f64 = 0.8;

/// The disk budget a soak runs with and why.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct DiskBudget {
    /// The budget, bytes.
    pub bytes: u64,
    /// `given` (`--max-disk`), `scaled` (to the duration and mode) or `free space`
    /// (the scaled default cut to 80 % of the free space).
    pub chosen_by: &'static str,
    /// What the scaled default would have been, bytes (equal to `bytes` unless the
    /// free space cut it).
    pub scaled_bytes: u64,
    /// Free bytes on the output folder's file system at the start; null when
    /// unknown.
    pub free_bytes: Option<u64>,
}

impl DiskBudget {
    /// The budget of a soak of `duration_s` in `mode`: `given` when set, else
    /// `max(5 GB, rate × duration)` cut to 80 % of `free_bytes`.
    pub fn choose(given: Option<u64>, mode: Mode, duration_s: f64, free: Option<u64>) -> Self {
        let rate = match mode {
            Mode::Lockstep => LOCKSTEP_BYTES_PER_S,
            Mode::Realtime => REALTIME_BYTES_PER_S,
        };
        let scaled = ((rate * duration_s) as u64).max(MIN_DEFAULT_BYTES);
        let (bytes, chosen_by) = match (given, free) {
            (Some(b), _) => (b, "given"),
            (None, Some(f)) if (scaled as f64) > f as f64 * FREE_SHARE => (
                ((f as f64 * FREE_SHARE) as u64).max(1_000_000),
                "free space",
            ),
            (None, _) => (scaled, "scaled"),
        };
        Self {
            bytes,
            chosen_by,
            scaled_bytes: scaled,
            free_bytes: free,
        }
    }

    /// One line for the console and soak.md.
    pub fn text(&self) -> String {
        let gb = |b: u64| b as f64 / 1e9;
        let free = self
            .free_bytes
            .map(|f| format!("; {:.1} GB free", gb(f)))
            .unwrap_or_default();
        match self.chosen_by {
            "given" if self.free_bytes.is_some_and(|f| self.bytes > f) => format!(
                "disk budget {:.1} GB (--max-disk), MORE than the {:.1} GB free: the recording may end early when the disk fills",
                gb(self.bytes),
                gb(self.free_bytes.unwrap_or(0))
            ),
            "given" => format!("disk budget {:.1} GB (--max-disk){free}", gb(self.bytes)),
            "free space" => format!(
                "disk budget {:.1} GB: 80 % of the free space, short of the {:.1} GB scaled to the duration, so the full rate may not last the whole soak{free}",
                gb(self.bytes),
                gb(self.scaled_bytes)
            ),
            _ => format!(
                "disk budget {:.1} GB (scaled to the duration; --max-disk to set){free}",
                gb(self.bytes)
            ),
        }
    }
}

/// Free bytes on the file system that holds `dir` (or its nearest existing
/// ancestor); `None` when it cannot be told.
#[allow(unsafe_code)]
pub fn free_bytes(dir: &Path) -> Option<u64> {
    let mut p = if dir.is_absolute() {
        dir.to_path_buf()
    } else {
        std::env::current_dir().ok()?.join(dir)
    };
    while !p.exists() {
        p = p.parent()?.to_path_buf();
    }
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).ok()?;
    let mut st = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: `c` is a NUL-terminated path that outlives the call, and `st` points
    // to writable memory of the size statvfs(3) fills.
    let rc = unsafe { libc::statvfs(c.as_ptr(), st.as_mut_ptr()) };
    if rc != 0 {
        return None;
    }
    // SAFETY: statvfs returned 0, so it filled the whole struct.
    let st = unsafe { st.assume_init() };
    Some(st.f_bavail.saturating_mul(st.f_frsize))
}

/// Splits the budget over the logger: 70 % for the full-rate recording, 15 % for
/// the decimated rest, 15 % for the flight recorder (at most four windows per
/// file, about 480 bytes per tick).
pub(crate) fn apply_disk_budget(cfg: &mut ResolvedRun, bytes: u64, flight_recorder_s: f64) {
    let b = bytes as f64;
    cfg.logger.max_full_rate_mb = (b * 0.70 / 1e6).max(1.0) as u64;
    cfg.logger.max_total_mb = (b * 0.85 / 1e6).max(1.0) as u64;
    cfg.logger.flight_recorder_ms = (flight_recorder_s * 1e3).round() as u64;
    let flight_file_bytes = 4.0 * flight_recorder_s * cfg.control_rate_hz() * 480.0;
    cfg.logger.flight_recorder_max =
        ((b * 0.15 / flight_file_bytes.max(1.0)) as u64).clamp(1, 100_000);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_scales_with_the_duration_and_mode() {
        let free = Some(1_000_000_000_000);
        let rt_1h = DiskBudget::choose(None, Mode::Realtime, 3600.0, free);
        assert_eq!(rt_1h.bytes, 10_800_000_000);
        assert_eq!(rt_1h.chosen_by, "scaled");
        // A 1 h realtime soak writes about 6.8 GB at full rate: under 70 %.
        assert!(6.84e9 < rt_1h.bytes as f64 * 0.70);
        let ls_10min = DiskBudget::choose(None, Mode::Lockstep, 600.0, free);
        assert_eq!(ls_10min.bytes, 12_000_000_000);
        // Short soaks keep the 5 GB floor.
        let short = DiskBudget::choose(None, Mode::Realtime, 60.0, free);
        assert_eq!(short.bytes, MIN_DEFAULT_BYTES);
    }

    #[test]
    fn the_default_stays_within_the_free_space_and_says_so() {
        let b = DiskBudget::choose(None, Mode::Lockstep, 3600.0, Some(40_000_000_000));
        assert_eq!(b.bytes, 32_000_000_000);
        assert_eq!(b.chosen_by, "free space");
        assert_eq!(b.scaled_bytes, 72_000_000_000);
        assert!(b.text().contains("80 % of the free space"), "{}", b.text());
    }

    #[test]
    fn a_given_budget_is_kept_and_warned_about_when_over_the_free_space() {
        let b = DiskBudget::choose(
            Some(50_000_000_000),
            Mode::Realtime,
            60.0,
            Some(1e10 as u64),
        );
        assert_eq!(b.bytes, 50_000_000_000);
        assert_eq!(b.chosen_by, "given");
        assert!(
            b.text().contains("MORE than the 10.0 GB free"),
            "{}",
            b.text()
        );
        let ok = DiskBudget::choose(Some(200_000_000), Mode::Realtime, 60.0, None);
        assert_eq!(ok.text(), "disk budget 0.2 GB (--max-disk)");
    }

    #[test]
    fn the_free_space_of_a_folder_yet_to_be_made_is_its_ancestors() {
        let tmp = std::env::temp_dir().join("maglev-no-such-dir/a/b");
        assert!(free_bytes(&tmp).is_some_and(|f| f > 0));
    }
}
