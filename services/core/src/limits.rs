//! The output limits a job carries from its submission into its run, and the reckoning of a
//! running job against them.

use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The output limits of one job, fixed at its submission from its owner's quotas and carried
/// into its run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobLimits {
    /// `max_spikes_per_job`.
    pub spikes: u64,
    /// `max_spikes_per_s`, if any.
    pub spikes_per_s: Option<u64>,
    /// `max_result_bytes`.
    pub result_bytes: u64,
    /// `max_store_bytes_per_user`.
    pub store_bytes_per_user: u64,
}

impl JobLimits {
    /// What a job may write when its service's configuration is silent.
    pub const DEFAULT: JobLimits =
        JobLimits { spikes: 5_000_000, spikes_per_s: None, result_bytes: 256 << 20, store_bytes_per_user: 4 << 30 };
}

/// Which limit a job passed, as the config files name it, and what it did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exceeded {
    /// The limit's name, e.g. `max_spikes_per_job`.
    pub limit: &'static str,
    /// What the job did, against what the limit allows.
    pub message: String,
}

/// A running job's output so far, against its [`JobLimits`].
#[derive(Debug)]
pub struct Reckoning {
    limits: JobLimits,
    started: Instant,
    spikes: u64,
    result_bytes: u64,
    store_bytes: u64,
}

impl Reckoning {
    /// A job starts under `limits`: its voltage traces will take `voltage_bytes`, and its owner
    /// keeps `owner_bytes` in the store already.
    pub fn new(limits: JobLimits, voltage_bytes: u64, owner_bytes: u64) -> Reckoning {
        Reckoning { limits, started: Instant::now(), spikes: 0, result_bytes: voltage_bytes, store_bytes: owner_bytes }
    }

    /// Recorded spikes the job may still make.
    pub fn spikes_left(&self) -> u64 {
        self.limits.spikes.saturating_sub(self.spikes)
    }

    /// The job's spike count passed its limit (the engine stopped it there).
    pub fn spikes_exceeded(&self) -> Exceeded {
        Exceeded {
            limit: "max_spikes_per_job",
            message: format!("the job made more than {} recorded spikes", self.limits.spikes),
        }
    }

    /// Count a batch of `spikes` spikes taking `bytes` in the store, or say which limit it would
    /// pass (the batch is then not kept).
    pub fn add_batch(&mut self, spikes: u64, bytes: u64) -> Result<(), Exceeded> {
        let limits = &self.limits;
        if self.spikes + spikes > limits.spikes {
            return Err(self.spikes_exceeded());
        }
        if self.result_bytes + bytes > limits.result_bytes {
            let message = format!("the job's result would pass {} bytes", limits.result_bytes);
            return Err(Exceeded { limit: "max_result_bytes", message });
        }
        if self.store_bytes + bytes > limits.store_bytes_per_user {
            let message = format!("the owner's results would pass {} bytes in the store", limits.store_bytes_per_user);
            return Err(Exceeded { limit: "max_store_bytes_per_user", message });
        }
        if let Some(rate) = limits.spikes_per_s {
            // Counted from the first second on, so that a short burst at the start is allowed.
            let seconds = self.started.elapsed().as_secs_f64().max(1.0);
            let made = self.spikes + spikes;
            if made as f64 > rate as f64 * seconds {
                let message =
                    format!("the job made {made} recorded spikes in {seconds:.1} s (at most {rate} per second)");
                return Err(Exceeded { limit: "max_spikes_per_s", message });
            }
        }
        self.spikes += spikes;
        self.result_bytes += bytes;
        self.store_bytes += bytes;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> JobLimits {
        JobLimits { spikes: 100, spikes_per_s: None, result_bytes: 1000, store_bytes_per_user: 5000 }
    }

    #[test]
    fn each_limit_is_named_when_a_batch_would_pass_it_and_nothing_is_counted_then() {
        let mut run = Reckoning::new(limits(), 0, 0);
        run.add_batch(60, 100).unwrap();
        assert_eq!(run.add_batch(41, 10).unwrap_err().limit, "max_spikes_per_job");
        assert_eq!(run.spikes_left(), 40);
        assert_eq!(run.add_batch(10, 901).unwrap_err().limit, "max_result_bytes");
        let mut voltages = Reckoning::new(limits(), 950, 0);
        assert_eq!(voltages.add_batch(1, 51).unwrap_err().limit, "max_result_bytes");
        let mut full_store = Reckoning::new(limits(), 0, 4990);
        assert_eq!(full_store.add_batch(1, 11).unwrap_err().limit, "max_store_bytes_per_user");
        let mut fast = Reckoning::new(JobLimits { spikes_per_s: Some(50), ..limits() }, 0, 0);
        fast.add_batch(50, 1).unwrap();
        assert_eq!(fast.add_batch(1, 1).unwrap_err().limit, "max_spikes_per_s");
    }
}
