//! `/metrics` in the Prometheus text format: jobs by state, queued jobs per owner, board
//! utilisation and faults, and histograms of the time jobs spend in each phase.

use s2_proto::service::JobState;
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

/// Upper bounds of the phase-time buckets, in seconds.
const BUCKETS_S: [f64; 12] = [0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.5, 1.0, 10.0, 60.0];

/// A cumulative histogram as Prometheus reads it.
#[derive(Debug, Clone, Default)]
struct Histogram {
    /// Observations at or under each bound of [`BUCKETS_S`].
    at_or_under: [u64; BUCKETS_S.len()],
    count: u64,
    sum_s: f64,
}

impl Histogram {
    fn observe(&mut self, seconds: f64) {
        for (bound, n) in BUCKETS_S.iter().zip(&mut self.at_or_under) {
            if seconds <= *bound {
                *n += 1;
            }
        }
        self.count += 1;
        self.sum_s += seconds;
    }
}

/// What the service counts as it runs (since it started).
#[derive(Debug, Default)]
pub struct Metrics {
    board_faults: AtomicU64,
    phases: Mutex<BTreeMap<&'static str, Histogram>>,
}

/// How far back board utilisation is measured.
pub const UTILISATION_WINDOW: Duration = Duration::from_secs(3600);

/// What the store says of a service at a scrape.
pub struct ServiceView<'a> {
    /// The service's name (a label of every series).
    pub name: &'a str,
    /// Jobs by state.
    pub counts: &'a HashMap<JobState, usize>,
    /// Queued jobs per owner.
    pub queued: &'a BTreeMap<String, usize>,
    /// For a service with a board: its utilisation over [`UTILISATION_WINDOW`] and whether it
    /// is quarantined.
    pub board: Option<(f64, bool)>,
}

impl Metrics {
    /// A board run ended in a fault.
    pub fn board_fault(&self) {
        self.board_faults.fetch_add(1, Ordering::Relaxed);
    }

    /// A job spent `took` in `phase`.
    pub fn observe_phase(&self, phase: JobState, took: Duration) {
        self.phases.lock().unwrap().entry(phase.name()).or_default().observe(took.as_secs_f64());
    }

    /// The exposition text of the counters with `view`.
    pub fn render(&self, view: &ServiceView) -> String {
        let name = view.name;
        let mut text = String::new();
        text.push_str("# HELP s2_jobs Jobs by state.\n# TYPE s2_jobs gauge\n");
        for state in JobState::ALL {
            let n = view.counts.get(&state).copied().unwrap_or(0);
            let _ = writeln!(text, "s2_jobs{{service=\"{name}\",state=\"{}\"}} {n}", state.name());
        }
        text.push_str("# HELP s2_queued_jobs Queued jobs per owner.\n# TYPE s2_queued_jobs gauge\n");
        for (owner, n) in view.queued {
            let _ = writeln!(text, "s2_queued_jobs{{service=\"{name}\",owner=\"{}\"}} {n}", escape(owner));
        }
        if let Some((utilisation, quarantined)) = view.board {
            let _ = write!(
                text,
                "# HELP s2_board_utilisation Fraction of the last hour the board ran jobs.\n# TYPE s2_board_utilisation gauge\n\
                 s2_board_utilisation{{service=\"{name}\"}} {utilisation:.4}\n\
                 # HELP s2_board_faults_total Board runs that ended in a fault.\n# TYPE s2_board_faults_total counter\n\
                 s2_board_faults_total{{service=\"{name}\"}} {}\n\
                 # HELP s2_board_quarantined Whether the board is quarantined.\n# TYPE s2_board_quarantined gauge\n\
                 s2_board_quarantined{{service=\"{name}\"}} {}\n",
                self.board_faults.load(Ordering::Relaxed),
                u8::from(quarantined),
            );
        }
        text.push_str("# HELP s2_phase_seconds Time jobs spent in each phase.\n# TYPE s2_phase_seconds histogram\n");
        for (phase, histogram) in self.phases.lock().unwrap().iter() {
            let labels = format!("service=\"{name}\",phase=\"{phase}\"");
            for (bound, n) in BUCKETS_S.iter().zip(&histogram.at_or_under) {
                let _ = writeln!(text, "s2_phase_seconds_bucket{{{labels},le=\"{bound}\"}} {n}");
            }
            let _ = writeln!(text, "s2_phase_seconds_bucket{{{labels},le=\"+Inf\"}} {}", histogram.count);
            let _ = writeln!(text, "s2_phase_seconds_sum{{{labels}}} {}", histogram.sum_s);
            let _ = writeln!(text, "s2_phase_seconds_count{{{labels}}} {}", histogram.count);
        }
        text
    }
}

/// A label value with `\`, `"` and newlines escaped.
fn escape(value: &str) -> String {
    value.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_are_cumulative() {
        let mut h = Histogram::default();
        for s in [0.0001, 0.003, 0.003, 2.0, 100.0] {
            h.observe(s);
        }
        assert_eq!(h.at_or_under, [1, 1, 1, 3, 3, 3, 3, 3, 3, 3, 4, 4]);
        assert_eq!(h.count, 5);
        assert!((h.sum_s - 102.0061).abs() < 1e-9);
        assert_eq!(escape("a\"b\\c"), "a\\\"b\\\\c");
    }
}
