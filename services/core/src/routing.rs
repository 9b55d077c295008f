//! Which runner takes which jobs: each runner with the targets it takes, and the board's health
//! — faults in a row quarantine it, and while it is quarantined the CPU twin also takes
//! `target: any`.

use crate::error::ServiceError;
use crate::runner::Runner;
use s2_proto::service::{BoardFault, RunnerDescription, Submission, Target, LAB_FAULTS};
use std::sync::{Arc, Mutex};

/// A runner and the submission targets it takes.
pub type RunnerTargets = (Arc<dyn Runner>, Vec<Target>);

/// The board's health as faults in a row and the reason of a quarantine, and its last faults.
#[derive(Debug, Default)]
struct Health {
    consecutive_faults: u32,
    quarantine_reason: Option<String>,
    /// Newest first, at most `LAB_FAULTS`.
    recent: std::collections::VecDeque<BoardFault>,
}

/// The runners of a service and where each submission goes.
pub struct Routing {
    runners: Vec<RunnerTargets>,
    health: Mutex<Health>,
    /// Board faults in a row that quarantine the board.
    quarantine_after: u32,
}

/// The board's health as the admin state reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardHealth {
    /// Board faults in a row.
    pub consecutive_faults: u32,
    /// Faults in a row that quarantine the board.
    pub quarantine_after: u32,
    /// Why the board is quarantined, if it is.
    pub quarantine_reason: Option<String>,
    /// The last faults, newest first.
    pub recent_faults: Vec<BoardFault>,
}

impl Routing {
    /// `runners`, each with the targets it takes; the board is quarantined after
    /// `quarantine_after` faults in a row (at least 1).
    pub fn new(runners: Vec<RunnerTargets>, quarantine_after: u32) -> Routing {
        Routing { runners, health: Mutex::new(Health::default()), quarantine_after: quarantine_after.max(1) }
    }

    /// How many runners there are (one worker each).
    pub fn len(&self) -> usize {
        self.runners.len()
    }

    /// Whether the service has no runner at all.
    pub fn is_empty(&self) -> bool {
        self.runners.is_empty()
    }

    /// Runner `index`.
    pub fn runner(&self, index: usize) -> &Arc<dyn Runner> {
        &self.runners[index].0
    }

    /// The runner that drives a board, with how it maps jobs onto it; `None` without a board.
    pub fn board(&self) -> Option<(&Arc<dyn Runner>, s2_board::mapper::MapOptions)> {
        self.runners.iter().find_map(|(runner, _)| runner.map_options().map(|options| (runner, options)))
    }

    /// The kinds of target the runners take, as the service describes itself: `board`, `sim`,
    /// `any` (a board's own `board:NAME` is the lab's to list).
    pub fn targets(&self) -> Vec<Target> {
        [Target::Board, Target::Sim, Target::Any].into_iter().filter(|&t| self.serves(t)).collect()
    }

    /// Whether some runner takes `target`.
    pub fn serves(&self, target: Target) -> bool {
        self.runners.iter().any(|(_, targets)| targets.contains(&target))
    }

    /// The targets runner `index` takes now: a quarantined board takes none, and the CPU twin
    /// then also takes `target: any`.
    pub fn takes(&self, index: usize) -> Vec<Target> {
        let (runner, targets) = &self.runners[index];
        if !self.quarantined() {
            return targets.clone();
        }
        match runner.target() {
            Target::Board => Vec::new(),
            _ if self.serves(Target::Board) && !targets.contains(&Target::Any) => {
                targets.iter().copied().chain([Target::Any]).collect()
            }
            _ => targets.clone(),
        }
    }

    /// Where a submission runs: its target, except that a live `any` job goes to a runner that
    /// runs live jobs (the CPU twin), and a live job for a runner that cannot is refused.
    pub fn target_of(&self, submission: &Submission) -> Result<Target, ServiceError> {
        if submission.live.is_none() {
            return Ok(submission.target);
        }
        let live_targets: Vec<Target> =
            self.runners.iter().filter(|(runner, _)| runner.runs_live()).flat_map(|(_, t)| t.clone()).collect();
        match submission.target {
            Target::Any if !live_targets.contains(&Target::Any) => live_targets
                .iter()
                .copied()
                .find(|&t| t != Target::Any)
                .ok_or(ServiceError::LiveUnsupported(Target::Any.name().into_owned())),
            target if self.serves(target) && !live_targets.contains(&target) => {
                Err(ServiceError::LiveUnsupported(target.name().into_owned()))
            }
            target => Ok(target),
        }
    }

    /// What each runner reports about itself (for `/v1/board`).
    pub fn describe(&self) -> Vec<RunnerDescription> {
        self.runners
            .iter()
            .enumerate()
            .map(|(index, (runner, _))| RunnerDescription {
                runs: runner.target(),
                takes: self.takes(index),
                status: runner.status(),
            })
            .collect()
    }

    /// Whether the board is out of service.
    pub fn quarantined(&self) -> bool {
        self.health.lock().unwrap().quarantine_reason.is_some()
    }

    /// Take the board out of service by hand.
    pub fn quarantine(&self, by: &str) {
        self.health.lock().unwrap().quarantine_reason = Some(format!("quarantined by {by}"));
    }

    /// Put the board back in service, its fault count cleared (its recent faults stay listed).
    pub fn release(&self) {
        let mut health = self.health.lock().unwrap();
        health.consecutive_faults = 0;
        health.quarantine_reason = None;
    }

    /// The board's health now.
    pub fn health(&self) -> BoardHealth {
        let health = self.health.lock().unwrap();
        BoardHealth {
            consecutive_faults: health.consecutive_faults,
            quarantine_after: self.quarantine_after,
            quarantine_reason: health.quarantine_reason.clone(),
            recent_faults: health.recent.iter().cloned().collect(),
        }
    }

    /// A board run ended (with `fault`'s message if it faulted): count faults in a row and
    /// quarantine the board at the limit.
    pub fn board_outcome(&self, fault: Option<&str>) {
        let mut health = self.health.lock().unwrap();
        let Some(message) = fault else {
            health.consecutive_faults = 0;
            return;
        };
        health.consecutive_faults += 1;
        health.recent.push_front(BoardFault { at_ms: crate::store::now_ms(), message: message.to_string() });
        health.recent.truncate(LAB_FAULTS);
        if health.consecutive_faults >= self.quarantine_after && health.quarantine_reason.is_none() {
            tracing::error!(faults = health.consecutive_faults, %message, "board quarantined");
            health.quarantine_reason =
                Some(format!("{} board faults in a row; the last: {message}", health.consecutive_faults));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_faults_are_kept_newest_first_and_a_release_keeps_them() {
        let routing = Routing::new(Vec::new(), 3);
        for k in 0..LAB_FAULTS + 5 {
            routing.board_outcome(Some(&format!("fault {k}")));
        }
        let health = routing.health();
        assert!(health.quarantine_reason.is_some());
        assert_eq!(health.recent_faults.len(), LAB_FAULTS);
        assert_eq!(health.recent_faults[0].message, format!("fault {}", LAB_FAULTS + 4));
        routing.board_outcome(None);
        routing.release();
        let health = routing.health();
        assert_eq!((health.consecutive_faults, health.quarantine_reason), (0, None));
        assert_eq!(health.recent_faults.len(), LAB_FAULTS, "the lab still shows them");
    }
}
