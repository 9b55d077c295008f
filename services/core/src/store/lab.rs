//! The lab's services as the store they share knows them: each joins under a name unique among
//! those alive, says every second what it does, and takes jobs in its name. A service silent for
//! [`MEMBER_SILENT_MS`] is gone: any other takes the jobs it was running back to the queue.

use super::sql::args;
use super::{now_ms, parse_target, Interrupted, Store, StoreError};
use s2_proto::service::{LabMember, MemberState, Target, MEMBER_SILENT_MS};

/// A service joining the lab.
#[derive(Debug, Clone, Copy)]
pub struct NewMember<'a> {
    /// Its name in the lab.
    pub name: &'a str,
    /// The program, e.g. `s2-gateway`.
    pub service: &'a str,
    /// Its board as it describes it (none for a simulation service).
    pub board: Option<&'a str>,
    /// Its board's chips (none for a simulation service).
    pub chips: Option<u32>,
    /// The targets its workers take.
    pub serves: &'a [Target],
}

/// This store's service in the lab: its name and the instance that holds it (made anew at every
/// start, so a restarted service never mistakes its predecessor's claims for its own).
#[derive(Debug, Clone)]
pub(super) struct Membership {
    pub(super) name: String,
    instance: String,
}

/// Jobs a service was running when it stopped.
/// Rows (jobs, sessions) claimed by this service's last instance (`?1`) or by no service: at a
/// start, the instance of this start has claimed nothing yet, so every claim in its name is its
/// predecessor's.
pub(super) const OWN_CLAIMS: &str = "(claimed_by IS NULL OR claimed_by = ?1)";

/// Rows claimed by a service other than this one (`?1`) that has gone silent or left the lab.
pub(super) fn orphaned_claims() -> String {
    let silent_since = now_ms().saturating_sub(MEMBER_SILENT_MS);
    format!(
        "claimed_by IS NOT NULL AND claimed_by <> ?1 AND claimed_by NOT IN
             (SELECT name FROM members WHERE seen_ms >= {silent_since})"
    )
}

pub(super) const INTERRUPTED: &str = "state IN ('submitted', 'mapping', 'loading', 'running', 'reading')";

/// How often a joining service looks again whether a service of its name has gone quiet.
const JOIN_RETRY: std::time::Duration = std::time::Duration::from_millis(250);

fn this_host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").map(|h| h.trim().to_string()).unwrap_or_default()
}

impl Store {
    /// Join the lab as `member`. A name held by a service heard from within
    /// [`MEMBER_SILENT_MS`] is waited for (a restarted service's predecessor, killed, falls
    /// silent) unless that service was a process of this host that no longer exists; one still
    /// heard from after that is refused with [`StoreError::NameTaken`].
    pub fn join(&self, member: &NewMember<'_>) -> Result<(), StoreError> {
        s2_proto::service::MemberName::new(member.name).map_err(StoreError::BadName)?;
        let mut bytes = [0u8; 16];
        getrandom::getrandom(&mut bytes).expect("the operating system's random generator");
        let instance: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        let (host, pid) = (this_host(), std::process::id());
        let serves: Vec<String> = member.serves.iter().map(|t| t.name().into_owned()).collect();
        let deadline = std::time::Instant::now() + std::time::Duration::from_millis(MEMBER_SILENT_MS + 1000);
        loop {
            let taken = self.transaction(|tx| {
                let holder =
                    tx.query_opt("SELECT host, pid, seen_ms FROM members WHERE name = ?1", args![member.name])?;
                if let Some(holder) = holder {
                    let (their_host, their_pid, seen): (String, u32, u64) =
                        (holder.get(0)?, holder.get(1)?, holder.get(2)?);
                    let gone = their_host == host && !std::path::Path::new(&format!("/proc/{their_pid}")).exists();
                    let silent = now_ms().saturating_sub(seen) >= MEMBER_SILENT_MS;
                    // This very process joining again (a service made anew in it) takes its name back.
                    let itself = their_host == host && their_pid == pid;
                    if !(gone || silent || itself) {
                        return Ok(Some(now_ms().saturating_sub(seen)));
                    }
                }
                tx.execute("DELETE FROM members WHERE name = ?1", args![member.name])?;
                tx.execute(
                    "INSERT INTO members (name, service, board, serves, state, running, instance, host, pid, seen_ms, chips)
                     VALUES (?1, ?2, ?3, ?4, 'idle', 0, ?5, ?6, ?7, ?8, ?9)",
                    args![
                        member.name,
                        member.service,
                        member.board,
                        &serves.join(","),
                        &instance,
                        &host,
                        pid,
                        now_ms(),
                        member.chips
                    ],
                )?;
                Ok(None)
            })?;
            match taken {
                None => break,
                Some(seen_ms_ago) if std::time::Instant::now() >= deadline => {
                    return Err(StoreError::NameTaken { name: member.name.to_string(), seen_ms_ago })
                }
                Some(_) => std::thread::sleep(JOIN_RETRY),
            }
        }
        *self.membership.lock().unwrap() = Some(Membership { name: member.name.to_string(), instance });
        Ok(())
    }

    /// This store's service's name in the lab, once it joined.
    pub fn member_name(&self) -> Option<String> {
        self.membership.lock().unwrap().as_ref().map(|m| m.name.clone())
    }

    /// Tell the lab what this service does now. A service whose name another took (it fell
    /// silent, and a service of its name joined) is told so: [`StoreError::NameTaken`].
    pub fn heartbeat(&self, state: MemberState, running: u32) -> Result<(), StoreError> {
        let Some(me) = self.membership.lock().unwrap().clone() else { return Ok(()) };
        let updated = self.session(|s| {
            s.execute(
                "UPDATE members SET state = ?3, running = ?4, seen_ms = ?5 WHERE name = ?1 AND instance = ?2",
                args![&me.name, &me.instance, state.name(), running, now_ms()],
            )
        })?;
        if updated == 0 {
            return Err(StoreError::NameTaken { name: me.name, seen_ms_ago: 0 });
        }
        Ok(())
    }

    /// The lab's services heard from in the last hour, by name.
    pub fn members(&self) -> Result<Vec<LabMember>, StoreError> {
        let now = now_ms();
        let rows = self.session(|s| {
            s.query(
                "SELECT name, service, board, serves, state, running, seen_ms, chips FROM members WHERE seen_ms >= ?1 ORDER BY name",
                args![now.saturating_sub(3_600_000)],
            )
        })?;
        rows.iter()
            .map(|r| {
                let seen_ms_ago = now.saturating_sub(r.get(6)?);
                let state = r.get::<String>(4)?;
                let state =
                    MemberState::parse(&state).ok_or_else(|| StoreError::Corrupt(format!("member state {state:?}")))?;
                let serves = r.get::<String>(3)?;
                Ok(LabMember {
                    name: r.get(0)?,
                    service: r.get(1)?,
                    board: r.get(2)?,
                    chips: r.get(7)?,
                    serves: serves.split(',').filter(|t| !t.is_empty()).map(parse_target).collect::<Result<_, _>>()?,
                    state: if seen_ms_ago >= MEMBER_SILENT_MS { MemberState::Silent } else { state },
                    running: r.get(5)?,
                    seen_ms_ago,
                })
            })
            .collect()
    }

    /// Ask the service running job `id` to cancel it (it looks every half second); false if
    /// the job is not running.
    pub fn ask_cancel(&self, id: &str) -> Result<bool, StoreError> {
        let asked = self.session(|s| {
            s.execute(&format!("UPDATE jobs SET cancel_asked = 1 WHERE id = ?1 AND {INTERRUPTED}"), args![id])
        })?;
        Ok(asked > 0)
    }

    /// The jobs this service runs whose cancellation was asked through another service.
    pub fn cancels_asked(&self) -> Result<Vec<String>, StoreError> {
        let Some(me) = self.member_name() else { return Ok(Vec::new()) };
        let rows = self.session(|s| {
            s.query(
                &format!("SELECT id FROM jobs WHERE claimed_by = ?1 AND cancel_asked = 1 AND {INTERRUPTED}"),
                args![&me],
            )
        })?;
        rows.iter().map(|r| r.get(0)).collect()
    }

    /// The jobs this service was running when it last stopped go back to the queue (see
    /// [`Store::requeue_interrupted`]); those of no service (taken before services joined a lab)
    /// too.
    pub fn requeue_interrupted(&self, max_crashes: u32) -> Result<Interrupted, StoreError> {
        let me = self.member_name();
        self.requeue_where(OWN_CLAIMS, me.as_deref(), max_crashes)
    }

    /// The jobs of services gone silent (or gone from the lab) go back to the queue, as if each
    /// had restarted; none of this service's own.
    pub fn requeue_orphans(&self, max_crashes: u32) -> Result<Interrupted, StoreError> {
        let Some(me) = self.member_name() else { return Ok(Interrupted::default()) };
        let orphaned = orphaned_claims();
        self.requeue_where(&orphaned, Some(&me), max_crashes)
    }

    /// Jobs interrupted by a crash go back to the queue; their partial batches are dropped so the
    /// rerun writes the same sequence from 0. A live job cannot be rerun (its robot steered it in
    /// real time): it fails with `interrupted`, its batches kept. A job that was running through
    /// `max_crashes` crashes is taken as their cause: it fails with `crashed_service`, so that
    /// it cannot take the service down again at every start. A job whose cancellation was asked
    /// is cancelled. `whose` (with `?1` for `me`)
    /// picks the jobs; where services share a store, a job another is requeueing is skipped.
    fn requeue_where(&self, whose: &str, me: Option<&str>, max_crashes: u32) -> Result<Interrupted, StoreError> {
        self.transaction(|tx| {
            let lock = if tx.postgres() { " FOR UPDATE SKIP LOCKED" } else { "" };
            let jobs = tx.query(
                &format!(
                    "SELECT id, live IS NOT NULL, crashes, cancel_asked FROM jobs WHERE {INTERRUPTED} AND {whose} ORDER BY seq{lock}"
                ),
                args![me],
            )?;
            let at = now_ms();
            let mut outcome = Interrupted::default();
            for row in jobs {
                let (id, live, crashes, cancel_asked): (String, bool, u32, bool) =
                    (row.get(0)?, row.get(1)?, row.get::<u32>(2)? + 1, row.get(3)?);
                tx.execute("UPDATE jobs SET crashes = ?2 WHERE id = ?1", args![&id, crashes])?;
                // The state it ends in, with its reason and message; none: back to the queue.
                let end = if cancel_asked {
                    Some(("cancelled", "cancelled", "cancelled; the service running it stopped".to_string()))
                } else if live {
                    Some(("failed", "interrupted", "the service stopped during the live run".to_string()))
                } else if crashes >= max_crashes {
                    Some((
                        "failed",
                        "crashed_service",
                        format!("the service stopped {crashes} times while the job ran; it is taken as the cause"),
                    ))
                } else {
                    None
                };
                if let Some((state, reason, message)) = end {
                    tx.execute(
                        "UPDATE jobs SET state = ?2, reason = ?3, message = ?4, ended_ms = ?5 WHERE id = ?1",
                        args![&id, state, reason, &message, at],
                    )?;
                    tx.execute(
                        "INSERT INTO transitions (job, state, at_ms) VALUES (?1, ?2, ?3)",
                        args![&id, state, at],
                    )?;
                    if cancel_asked { &mut outcome.cancelled } else { &mut outcome.failed }.push(id);
                } else {
                    tx.execute("DELETE FROM batches WHERE job = ?1", args![&id])?;
                    tx.execute("UPDATE jobs SET state = 'queued', claimed_by = NULL WHERE id = ?1", args![&id])?;
                    tx.execute(
                        "INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'queued', ?2)",
                        args![&id, at],
                    )?;
                    outcome.requeued.push(id);
                }
            }
            if !outcome.requeued.is_empty() {
                super::notify_queued(tx)?;
            }
            Ok(outcome)
        })
    }
}
