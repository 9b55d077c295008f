//! Per-owner quotas: one set of optional limits, layered service → group → user (the config
//! files and the tokens file both write it), the check a submission must pass, and the output
//! limits a job carries from its submission into its run ([`JobLimits`]).

use crate::error::ServiceError;
use crate::limits::JobLimits;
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
    /// Recorded spikes one job may make (default [`Quotas::DEFAULT_OUTPUT`]); a job past it fails
    /// with `limit_exceeded`, its batches up to the limit kept.
    pub max_spikes_per_job: Option<u64>,
    /// Recorded voltage samples (neurons × steps) one job may ask for; checked at submission.
    pub max_voltage_samples_per_job: Option<u64>,
    /// Recorded spikes per second of a job's run, over its first second and after.
    pub max_spikes_per_s: Option<u64>,
    /// Bytes of one job's result: its stored spike batches and voltage traces.
    pub max_result_bytes: Option<u64>,
    /// Bytes of spike batches and results one owner may keep in the store.
    pub max_store_bytes_per_user: Option<u64>,
    /// Highest priority a user may give a job (admins give any); lowest is its negative.
    pub max_user_priority: Option<i32>,
    /// Sessions one owner may have queued or open at once.
    pub max_sessions_per_user: Option<u32>,
    /// Longest time limit of a session, in milliseconds.
    pub max_session_ms: Option<u64>,
}

impl Quotas {
    /// What a service allows when its configuration is silent: no job may write without bound.
    pub const DEFAULT_OUTPUT: Quotas = Quotas {
        max_queued_per_user: None,
        max_steps_per_job: None,
        board_seconds_per_day: None,
        max_spikes_per_job: Some(JobLimits::DEFAULT.spikes),
        max_voltage_samples_per_job: Some(10_000_000),
        max_spikes_per_s: JobLimits::DEFAULT.spikes_per_s,
        max_result_bytes: Some(JobLimits::DEFAULT.result_bytes),
        max_store_bytes_per_user: Some(JobLimits::DEFAULT.store_bytes_per_user),
        max_user_priority: Some(10),
        max_sessions_per_user: Some(2),
        max_session_ms: Some(s2_proto::service::DEFAULT_MAX_SESSION_MS),
    };

    /// `self`'s limits where it sets them, `base`'s elsewhere.
    pub fn over(&self, base: &Quotas) -> Quotas {
        Quotas {
            max_queued_per_user: self.max_queued_per_user.or(base.max_queued_per_user),
            max_steps_per_job: self.max_steps_per_job.or(base.max_steps_per_job),
            board_seconds_per_day: self.board_seconds_per_day.or(base.board_seconds_per_day),
            max_spikes_per_job: self.max_spikes_per_job.or(base.max_spikes_per_job),
            max_voltage_samples_per_job: self.max_voltage_samples_per_job.or(base.max_voltage_samples_per_job),
            max_spikes_per_s: self.max_spikes_per_s.or(base.max_spikes_per_s),
            max_result_bytes: self.max_result_bytes.or(base.max_result_bytes),
            max_store_bytes_per_user: self.max_store_bytes_per_user.or(base.max_store_bytes_per_user),
            max_user_priority: self.max_user_priority.or(base.max_user_priority),
            max_sessions_per_user: self.max_sessions_per_user.or(base.max_sessions_per_user),
            max_session_ms: self.max_session_ms.or(base.max_session_ms),
        }
    }

    /// The output limits a job of these quotas runs under.
    pub fn job_limits(&self) -> JobLimits {
        JobLimits {
            spikes: self.max_spikes_per_job.unwrap_or(u64::MAX),
            spikes_per_s: self.max_spikes_per_s,
            result_bytes: self.max_result_bytes.unwrap_or(u64::MAX),
            store_bytes_per_user: self.max_store_bytes_per_user.unwrap_or(u64::MAX),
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
        let samples = job.voltage_samples();
        if let Some(max) = self.max_voltage_samples_per_job.filter(|&max| samples > max) {
            return Err(ServiceError::Quota {
                quota: "max_voltage_samples_per_job",
                message: format!(
                    "the job records {samples} voltage samples (neurons × steps); at most {max} are allowed"
                ),
            });
        }
        // Voltages alone are a lower bound of the result's size.
        let voltage_bytes = samples * 4;
        if let Some(max) = self.max_result_bytes.filter(|&max| voltage_bytes > max) {
            return Err(ServiceError::Quota {
                quota: "max_result_bytes",
                message: format!("the job's voltage traces alone take {voltage_bytes} bytes; results may take {max}"),
            });
        }
        if let Some(max) = self.max_store_bytes_per_user {
            let used = store.bytes_of(owner)?;
            if used >= max {
                return Err(ServiceError::Quota {
                    quota: "max_store_bytes_per_user",
                    message: format!(
                        "{owner:?} keeps {used} bytes of results in the store (at most {max}); it refills as results expire"
                    ),
                });
            }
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
        self.check_board_time(store, owner, target)
    }

    /// Refuse a new session of `owner` for `target` past `max_sessions_per_user` or the board
    /// time of the day.
    pub fn check_session(&self, store: &Store, owner: &str, target: Target) -> Result<(), ServiceError> {
        if let Some(max) = self.max_sessions_per_user {
            let held = store.sessions_held(owner)?;
            if held >= max {
                return Err(ServiceError::Quota {
                    quota: "max_sessions_per_user",
                    message: format!("{owner:?} has {held} sessions queued or open (at most {max}); close one first"),
                });
            }
        }
        self.check_board_time(store, owner, target)
    }

    /// Refuse work of `owner` for `target` once its board time of the last 24 hours is used.
    fn check_board_time(&self, store: &Store, owner: &str, target: Target) -> Result<(), ServiceError> {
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
