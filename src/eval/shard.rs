//! `--shard i/n`: a deterministic slice of a sweep (1-based `i`), so that `n` machines
//! together run every episode exactly once.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Shard `index` of `count` (1 ≤ index ≤ count). It owns the jobs whose sweep position `p`
/// has `p mod count == index − 1` (round robin, so every shard sees every task).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    #[error("--shard expects i/n with whole numbers, e.g. 1/4; found {0:?}")]
    Syntax(String),
    #[error("--shard {index}/{count}: i must be between 1 and n (there are only {count} shards)")]
    OutOfRange { index: usize, count: usize },
    #[error("--shard {index}/0: the number of shards must be at least 1")]
    ZeroCount { index: usize },
}

impl Shard {
    /// Whether the job at sweep position `position` belongs to this shard.
    pub fn owns(&self, position: usize) -> bool {
        position % self.count == self.index - 1
    }
}

impl FromStr for Shard {
    type Err = ShardError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let syntax = || ShardError::Syntax(s.to_string());
        let (i, n) = s.trim().split_once('/').ok_or_else(syntax)?;
        let index: usize = i.trim().parse().map_err(|_| syntax())?;
        let count: usize = n.trim().parse().map_err(|_| syntax())?;
        if count == 0 {
            return Err(ShardError::ZeroCount { index });
        }
        if index == 0 || index > count {
            return Err(ShardError::OutOfRange { index, count });
        }
        Ok(Self { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        assert_eq!(
            "2/3".parse::<Shard>().unwrap(),
            Shard { index: 2, count: 3 }
        );
        assert_eq!(
            "3/2".parse::<Shard>().unwrap_err(),
            ShardError::OutOfRange { index: 3, count: 2 }
        );
        assert_eq!(
            "0/2".parse::<Shard>().unwrap_err(),
            ShardError::OutOfRange { index: 0, count: 2 }
        );
        assert_eq!(
            "1/0".parse::<Shard>().unwrap_err(),
            ShardError::ZeroCount { index: 1 }
        );
        assert!(matches!("1-2".parse::<Shard>(), Err(ShardError::Syntax(_))));
        assert!(matches!("a/2".parse::<Shard>(), Err(ShardError::Syntax(_))));
        assert!(matches!(
            "-1/2".parse::<Shard>(),
            Err(ShardError::Syntax(_))
        ));
        assert_eq!(
            "3/2".parse::<Shard>().unwrap_err().to_string(),
            "--shard 3/2: i must be between 1 and n (there are only 2 shards)"
        );
    }

    #[test]
    fn shards_partition_positions() {
        for count in 1..5 {
            for p in 0..23 {
                let owners = (1..=count)
                    .filter(|&i| Shard { index: i, count }.owns(p))
                    .count();
                assert_eq!(owners, 1, "position {p} of {count} shards");
            }
        }
    }
}
