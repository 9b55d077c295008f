//! Per-owner quotas: one set of optional limits, layered service → group → user (the config
//! files and the tokens file both write it), and the check a submission must pass.

use crate::error::ServiceError;
use crate::store::{now_ms, Store};
use s2_proto::service::{JobState, Target};
use s2_proto::Job;
use serde::Deserialize;

/// Per-owner limits of a shared service; `None` is unlimited (or, in an override, "as the
/// level below").
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quotas {
    /// Queued jobs one owner may have at once.
    pub max_queued_per_user: Option<u32>,
    /// Steps one job may run.
    pub max_steps_per_job: Option<u32>,
    /// Board time per owner over the last 24 hours.
    pub board_seconds_per_day: Option<u64>,
}

impl Quotas {
    /// `self`'s limits where it sets them, `base`'s elsewhere.
    pub fn over(&self, base: &Quotas) -> Quotas {
        Quotas {
            max_queued_per_user: self.max_queued_per_user.or(base.max_queued_per_user),
            max_steps_per_job: self.max_steps_per_job.or(base.max_steps_per_job),
            board_seconds_per_day: self.board_seconds_per_day.or(base.board_seconds_per_day),
        }
    }

    /// Refuse a submission of `job` by `owner` for `target` that would break one of these
    /// quotas, saying when it refills.
    pub fn check(&self, store: &Store, owner: &str, target: Target, job: &Job) -> Result<(), ServiceError> {
        if let Some(max) = self.max_steps_per_job.filter(|&max| job.run.steps > max) {
            return Err(ServiceError::Quota {
                quota: "max_steps_per_job",
                message: format!("the job has {} steps; at most {max} are allowed per job", job.run.steps),
            });
        }
        if let Some(max) = self.max_queued_per_user {
            let queued = store.counts(Some(owner))?.get(&JobState::Queued).copied().unwrap_or(0) as u32;
            if queued >= max {
                return Err(ServiceError::Quota {
                    quota: "max_queued_per_user",
                    message: format!("{owner:?} has {queued} queued jobs (at most {max}); it refills as they start"),
                });
            }
        }
        if let Some(seconds) = self.board_seconds_per_day.filter(|_| target != Target::Sim) {
            const DAY_MS: u64 = 24 * 3600 * 1000;
            let used = store.usage_since(now_ms().saturating_sub(DAY_MS))?;
            let used_ms = used.get(owner).copied().unwrap_or(0);
            if used_ms >= seconds * 1000 {
                return Err(ServiceError::Quota {
                    quota: "board_seconds_per_day",
                    message: format!(
                        "{owner:?} used {:.1} board-seconds in the last 24 h (at most {seconds}); it refills as that time leaves the 24-hour window",
                        used_ms as f64 / 1000.0
                    ),
                });
            }
        }
        Ok(())
    }
}
