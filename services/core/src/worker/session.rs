//! A worker holding a session: the session's runs, one after another as they come, each run
//! alone as a job of its own (never packed with another's, so the session's network stays on the
//! runner's PEs between them), until the session is closed, reaches its time limit or idle
//! timeout, its board is quarantined or the service stops. A run under way at the time limit
//! completes, or is cancelled where `session_limit_cancels_run` says so.

use super::{first_phase, stored_job};
use crate::service::Service;
use crate::store::now_ms;
use crate::store::HeldSession;
use s2_proto::service::SessionEnd;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

/// Longest wait for a session's next run before its deadlines are looked at again.
const LOOK_EVERY: Duration = Duration::from_millis(100);

impl Service {
    /// Hold `held` on runner `index` until it ends; then close it.
    pub(super) fn hold(&self, index: usize, held: &HeldSession) {
        let runner = self.routing.runner(index).clone();
        let span = tracing::info_span!("session", id = %held.id, target = %runner.target());
        let _entered = span.enter();
        tracing::info!(owner = %held.owner, limit_ms = held.limit_ms, idle_ms = held.idle_ms, "session open");
        let end = loop {
            if self.shutdown.load(Ordering::SeqCst) || self.routing.takes(index).is_empty() {
                break SessionEnd::Interrupted;
            }
            match self.store.session_due(held) {
                Ok(Some(end)) => break end,
                Ok(None) => {}
                Err(error) => {
                    tracing::error!(%error, "reading the session's deadlines");
                    std::thread::sleep(LOOK_EVERY);
                    continue;
                }
            }
            match self.store.next_session_run(&held.id, first_phase(runner.as_ref())) {
                Ok(Some(claimed)) => {
                    let flag = self.begin(runner.as_ref(), &claimed);
                    let job = stored_job(&claimed);
                    // Where so configured, the run is cancelled at the session's time limit.
                    let (ended, watch) = mpsc::channel::<()>();
                    let cancel = flag.clone();
                    let left = held.opened_ms.saturating_add(held.limit_ms).saturating_sub(now_ms());
                    let watchdog = self.session_limit_cancels_run.then(|| {
                        std::thread::spawn(move || {
                            if watch.recv_timeout(Duration::from_millis(left)) == Err(RecvTimeoutError::Timeout) {
                                cancel.store(true, Ordering::SeqCst);
                            }
                        })
                    });
                    self.execute(runner.as_ref(), claimed, job, flag);
                    drop(ended);
                    if let Some(watchdog) = watchdog {
                        let _ = watchdog.join();
                    }
                }
                Ok(None) => {
                    let (lock, condvar) = &self.work;
                    let guard = lock.lock().unwrap();
                    let _ = condvar.wait_timeout(guard, LOOK_EVERY);
                }
                Err(error) => {
                    tracing::error!(%error, "claiming the session's next run");
                    std::thread::sleep(LOOK_EVERY);
                }
            }
        };
        match self.store.close_session(&held.id, end) {
            Ok(()) => tracing::info!(end = end.name(), "session closed"),
            Err(error) => tracing::error!(%error, "closing the session"),
        }
    }
}
