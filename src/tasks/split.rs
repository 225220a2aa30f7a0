//! Dataset splits and their seeds (spec `tasks.md` §13).

use super::TaskError;
use serde::{Deserialize, Serialize};

/// Which part of the benchmark: it chooses the seeds and (for unseen variants) the colours/shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

/// First test seed; val seeds must stay below it.
pub const FIRST_TEST_SEED: u64 = 10001;

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }

    /// The split a seed belongs to when nothing else says: even → train, odd below 10001 → val,
    /// odd from 10001 → test.
    pub fn of_seed(seed: u64) -> Split {
        if seed.is_multiple_of(2) {
            Split::Train
        } else if seed < FIRST_TEST_SEED {
            Split::Val
        } else {
            Split::Test
        }
    }

    /// The split's first seed: train 0, val 1, test 10001.
    pub fn first_seed(self) -> u64 {
        match self {
            Split::Train => 0,
            Split::Val => 1,
            Split::Test => FIRST_TEST_SEED,
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Split {
    type Err = TaskError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "train" => Ok(Split::Train),
            "val" | "valid" | "validation" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            _ => Err(TaskError::UnknownSplit(s.to_string())),
        }
    }
}

/// `n` seeds of a split, two apart (train 0, 2, 4, …; val 1, 3, …; test 10001, 10003, …),
/// starting at `first` when given (the caller chooses its parity).
pub fn split_seeds(split: Split, n: usize, first: Option<u64>) -> Vec<u64> {
    let start = first.unwrap_or_else(|| split.first_seed());
    (0..n as u64).map(|i| start + 2 * i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_follow_the_original_protocol() {
        assert_eq!(split_seeds(Split::Train, 3, None), vec![0, 2, 4]);
        assert_eq!(split_seeds(Split::Val, 3, None), vec![1, 3, 5]);
        assert_eq!(split_seeds(Split::Test, 2, None), vec![10001, 10003]);
        assert_eq!(split_seeds(Split::Test, 2, Some(7)), vec![7, 9]);
        assert!(split_seeds(Split::Val, 0, None).is_empty());
    }

    #[test]
    fn seed_parity_gives_the_split() {
        for s in split_seeds(Split::Train, 50, None) {
            assert_eq!(Split::of_seed(s), Split::Train);
        }
        for s in split_seeds(Split::Val, 50, None) {
            assert_eq!(Split::of_seed(s), Split::Val);
        }
        for s in split_seeds(Split::Test, 50, None) {
            assert_eq!(Split::of_seed(s), Split::Test);
        }
    }

    #[test]
    fn split_names_round_trip() {
        for s in [Split::Train, Split::Val, Split::Test] {
            assert_eq!(s.as_str().parse::<Split>().unwrap(), s);
        }
        assert!("training-ish".parse::<Split>().is_err());
    }
}
