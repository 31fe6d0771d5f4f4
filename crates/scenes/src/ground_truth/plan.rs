//! Planning a job: the memory budget, what the machine has, and shards balanced by cost.

use serde::{Deserialize, Serialize};

/// A bound on the job's resident memory (peak RSS), in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MemoryBudget(pub u64);

impl MemoryBudget {
    /// A safe share of this machine: half of the memory available now, at most 3/4 of the
    /// total (8 GiB where /proc/meminfo cannot be read).
    pub fn for_this_machine() -> Self {
        match machine_memory() {
            Some((total, available)) => Self((available / 2).min(total / 4 * 3)),
            None => Self(8 << 30),
        }
    }

    /// `2G`, `512M`, `1.5GiB`, `300000000`: a size with an optional K/M/G/T suffix (powers of
    /// 1024; `B`, `iB` allowed).
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let t = text.trim();
        let split = t.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(t.len());
        let (number, unit) = t.split_at(split);
        let value: f64 = number.parse().map_err(|_| format!("{text:?} is not a size such as 2G or 512M"))?;
        let shift = match unit.trim().to_ascii_uppercase().trim_end_matches('B').trim_end_matches('I') {
            "" => 0,
            "K" => 10,
            "M" => 20,
            "G" => 30,
            "T" => 40,
            _ => return Err(format!("{text:?}: unknown unit {unit:?} (use K, M, G or T)")),
        };
        let bytes = value * (1u64 << shift) as f64;
        if !(bytes.is_finite() && bytes >= 1.0) {
            return Err(format!("{text:?}: a memory budget must be positive"));
        }
        Ok(Self(bytes as u64))
    }
}

impl std::fmt::Display for MemoryBudget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", human_bytes(self.0))
    }
}

/// `1.50 GiB`, `312 MiB`.
pub fn human_bytes(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= (1u64 << 30) as f64 {
        format!("{:.2} GiB", b / (1u64 << 30) as f64)
    } else if b >= (1u64 << 20) as f64 {
        format!("{:.0} MiB", b / (1u64 << 20) as f64)
    } else {
        format!("{:.0} KiB", b / 1024.0)
    }
}

/// (total, available) memory in bytes, from /proc/meminfo.
pub fn machine_memory() -> Option<(u64, u64)> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let field = |name: &str| -> Option<u64> {
        let line = info.lines().find(|l| l.starts_with(name))?;
        Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
    };
    Some((field("MemTotal:")?, field("MemAvailable:")?))
}

/// A `/proc/self/status` field in bytes (`VmRSS:`, `VmHWM:`).
fn own_status(name: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(name))?;
    Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
}

/// This process's resident memory now.
pub fn current_rss() -> Option<u64> {
    own_status("VmRSS:")
}

/// This process's peak resident memory so far.
pub fn peak_rss() -> Option<u64> {
    own_status("VmHWM:")
}

/// Part `index` of `count` of a job (`I/N`, 0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole job.
    pub const WHOLE: Self = Self { index: 0, count: 1 };

    pub fn new(index: usize, count: usize) -> std::result::Result<Self, String> {
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: need 0 ≤ I < N"));
        }
        Ok(Self { index, count })
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("{s:?}: expected I/N, e.g. 0/4"))?;
        let parse = |x: &str| x.trim().parse::<usize>().map_err(|_| format!("{s:?}: expected I/N, e.g. 0/4"));
        Self::new(parse(i)?, parse(n)?)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The shard of each column: the longest-processing-time rule (columns by decreasing cost,
/// each to the least-loaded shard; ties to the lower index), deterministic for given costs.
pub(crate) fn assign_shards(costs: &[u64], count: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| costs[b].cmp(&costs[a]).then(a.cmp(&b)));
    let mut load = vec![0u64; count];
    let mut shard_of = vec![0usize; costs.len()];
    for column in order {
        let lightest = (0..count).min_by_key(|&s| (load[s], s)).unwrap_or(0);
        load[lightest] += costs[column];
        shard_of[column] = lightest;
    }
    shard_of
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_units_and_bad_ones_are_named() {
        assert_eq!(MemoryBudget::parse("2G").unwrap().0, 2 << 30);
        assert_eq!(MemoryBudget::parse("512M").unwrap().0, 512 << 20);
        assert_eq!(MemoryBudget::parse("1.5GiB").unwrap().0, 3 << 29);
        assert_eq!(MemoryBudget::parse("1000").unwrap().0, 1000);
        assert!(MemoryBudget::parse("2X").unwrap_err().contains("unknown unit"));
        assert!(MemoryBudget::parse("-1G").unwrap_err().contains("not a size"));
        assert!(MemoryBudget::parse("0").is_err());
    }

    #[test]
    fn shards_parse_and_balance_by_cost() {
        assert_eq!("1/4".parse::<Shard>().unwrap(), Shard { index: 1, count: 4 });
        assert!("4/4".parse::<Shard>().is_err() && "x".parse::<Shard>().is_err());
        let costs = [10, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1];
        let shard_of = assign_shards(&costs, 2);
        let load = |s| costs.iter().zip(&shard_of).filter(|(_, &k)| k == s).map(|(c, _)| c).sum::<u64>();
        assert_eq!((load(0), load(1)), (10, 10), "by cost, not by count: {shard_of:?}");
        assert_eq!(shard_of, assign_shards(&costs, 2), "deterministic");
    }
}
