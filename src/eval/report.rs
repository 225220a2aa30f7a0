//! The sweep report: `--json` (summary, episodes, meta), the Markdown table and `--csv`.

use super::meta::Meta;
use super::record::EpisodeRecord;
use super::summary::{summarize, SummaryRow};
use crate::atomic_file::atomic_write;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// The `--json` document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    pub summary: Vec<SummaryRow>,
    pub episodes: Vec<EpisodeRecord>,
    pub meta: Meta,
}

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not a sweep report (`cliport eval --json` output): {source}")]
    Parse {
        path: String,
        source: serde_json::Error,
    },
}

impl SweepReport {
    /// Builds the report of `episodes` (sorted into sweep order here) with summaries.
    pub fn new(mut episodes: Vec<EpisodeRecord>, meta: Meta) -> Self {
        episodes.sort_by_key(|e| e.job);
        let summary = summarize(&episodes, &meta.agent);
        Self {
            summary,
            episodes,
            meta,
        }
    }

    /// Pretty JSON text.
    pub fn to_json(&self) -> String {
        // Serialising plain data with string keys cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }

    /// Writes the JSON report atomically.
    pub fn write_json(&self, path: &Path) -> Result<(), ReportError> {
        atomic_write(path, self.to_json().as_bytes()).map_err(|source| ReportError::Write {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads a JSON report written by [`Self::write_json`].
    pub fn read_json(path: &Path) -> Result<Self, ReportError> {
        let text = std::fs::read_to_string(path).map_err(|source| ReportError::Read {
            path: path.display().to_string(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|source| ReportError::Parse {
            path: path.display().to_string(),
            source,
        })
    }

    /// The Markdown table: one row per task × template.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "| task | template | episodes | mean reward | ± CI95 | success % | mean steps | missed picks / ep | picked goal % | picked other % | picked nothing % |"
        );
        let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for r in &self.summary {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.3} | {:.3} | {:.1} | {:.2} | {:.2} | {} | {} | {} |",
                r.task,
                markdown_cell(&r.template),
                r.episodes,
                r.mean_reward,
                r.ci95,
                100.0 * r.success_rate,
                r.mean_steps,
                r.mean_missed_picks,
                percent_cell(r.picked_goal),
                percent_cell(r.picked_other),
                percent_cell(r.picked_nothing)
            );
        }
        s
    }

    /// CSV of the summary (RFC 4180 quoting).
    pub fn to_csv(&self) -> String {
        let mut s = String::from(
            "task,agent,template_index,template,episodes,mean_reward,ci95,success_rate,mean_steps,mean_missed_picks,picked_goal,picked_other,picked_nothing\n",
        );
        for r in &self.summary {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                csv_field(&r.task),
                csv_field(&r.agent),
                r.template_index,
                csv_field(&r.template),
                r.episodes,
                r.mean_reward,
                r.ci95,
                r.success_rate,
                r.mean_steps,
                r.mean_missed_picks,
                csv_share(r.picked_goal),
                csv_share(r.picked_other),
                csv_share(r.picked_nothing)
            );
        }
        s
    }

    /// Writes the CSV atomically.
    pub fn write_csv(&self, path: &Path) -> Result<(), ReportError> {
        atomic_write(path, self.to_csv().as_bytes()).map_err(|source| ReportError::Write {
            path: path.display().to_string(),
            source,
        })
    }
}

fn markdown_cell(s: &str) -> String {
    format!("`{}`", s.replace('|', "\\|").replace('`', "'"))
}

/// A share as a percentage with one decimal; `—` when unknown.
fn percent_cell(share: Option<f64>) -> String {
    share.map_or_else(|| "—".to_string(), |x| format!("{:.1}", 100.0 * x))
}

/// A share as it is (empty when unknown).
fn csv_share(share: Option<f64>) -> String {
    share.map(|x| x.to_string()).unwrap_or_default()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_only_when_needed() {
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(csv_field("a, b"), "\"a, b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }

    #[test]
    fn markdown_cell_escapes_pipes() {
        assert_eq!(markdown_cell("a|b"), "`a\\|b`");
    }

    #[test]
    fn unknown_pick_shares_show_as_a_dash_and_an_empty_field() {
        assert_eq!(percent_cell(Some(0.25)), "25.0");
        assert_eq!(percent_cell(None), "—");
        assert_eq!(csv_share(Some(0.25)), "0.25");
        assert_eq!(csv_share(None), "");
    }
}
