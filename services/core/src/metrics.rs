//! `/metrics` in the Prometheus text format: jobs by state, queued jobs per owner, board
//! utilisation and faults, and histograms of the time jobs spend in each phase.

use crate::service::Service;
use s2_proto::service::{JobState, Target};
use std::collections::BTreeMap;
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
    pub board_faults: AtomicU64,
    phases: Mutex<BTreeMap<&'static str, Histogram>>,
}

impl Metrics {
    pub fn observe_phase(&self, phase: JobState, took: Duration) {
        self.phases.lock().unwrap().entry(phase.name()).or_default().observe(took.as_secs_f64());
    }
}

/// How far back board utilisation is measured.
const UTILISATION_WINDOW: Duration = Duration::from_secs(3600);

/// The exposition text of `service`'s metrics.
pub fn render(service: &Service) -> Result<String, crate::store::StoreError> {
    let name = &service.name;
    let mut text = String::new();
    let counts = service.store.counts(None)?;
    text.push_str("# HELP s2_jobs Jobs by state.\n# TYPE s2_jobs gauge\n");
    for state in JobState::ALL {
        let n = counts.get(&state).copied().unwrap_or(0);
        let _ = writeln!(text, "s2_jobs{{service=\"{name}\",state=\"{}\"}} {n}", state.name());
    }
    let mut queued: BTreeMap<String, usize> = BTreeMap::new();
    for job in service.store.queued(&[Target::Board, Target::Sim, Target::Any])? {
        *queued.entry(job.owner).or_default() += 1;
    }
    text.push_str("# HELP s2_queued_jobs Queued jobs per owner.\n# TYPE s2_queued_jobs gauge\n");
    for (owner, n) in &queued {
        let _ = writeln!(text, "s2_queued_jobs{{service=\"{name}\",owner=\"{}\"}} {n}", escape(owner));
    }
    if service.serves(Target::Board) {
        let since = crate::store::now_ms().saturating_sub(UTILISATION_WINDOW.as_millis() as u64);
        let busy_ms: u64 = service.store.usage_since(since)?.values().sum();
        let admin = service.admin_state();
        let _ = write!(
            text,
            "# HELP s2_board_utilisation Fraction of the last hour the board ran jobs.\n# TYPE s2_board_utilisation gauge\n\
             s2_board_utilisation{{service=\"{name}\"}} {:.4}\n\
             # HELP s2_board_faults_total Board runs that ended in a fault.\n# TYPE s2_board_faults_total counter\n\
             s2_board_faults_total{{service=\"{name}\"}} {}\n\
             # HELP s2_board_quarantined Whether the board is quarantined.\n# TYPE s2_board_quarantined gauge\n\
             s2_board_quarantined{{service=\"{name}\"}} {}\n",
            (busy_ms as f64 / UTILISATION_WINDOW.as_millis() as f64).min(1.0),
            service.metrics.board_faults.load(Ordering::Relaxed),
            u8::from(admin.quarantined),
        );
    }
    text.push_str("# HELP s2_phase_seconds Time jobs spent in each phase.\n# TYPE s2_phase_seconds histogram\n");
    for (phase, histogram) in service.metrics.phases.lock().unwrap().iter() {
        let labels = format!("service=\"{name}\",phase=\"{phase}\"");
        for (bound, n) in BUCKETS_S.iter().zip(&histogram.at_or_under) {
            let _ = writeln!(text, "s2_phase_seconds_bucket{{{labels},le=\"{bound}\"}} {n}");
        }
        let _ = writeln!(text, "s2_phase_seconds_bucket{{{labels},le=\"+Inf\"}} {}", histogram.count);
        let _ = writeln!(text, "s2_phase_seconds_sum{{{labels}}} {}", histogram.sum_s);
        let _ = writeln!(text, "s2_phase_seconds_count{{{labels}}} {}", histogram.count);
    }
    Ok(text)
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
