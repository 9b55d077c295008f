//! Who may hold how much of the HTTP server, so that one caller cannot lock out the others.
//!
//! A connection is *anonymous* until a request on it is authenticated: then it is charged to
//! that identity for the rest of its life. Anonymous connections (request heads still coming,
//! health checks, the web interface's files) have a budget of their own, in all and per peer
//! address; when a new one finds it full, the one that has waited longest for a request head is
//! closed — a slowly sent head loses its place to a prompt one, so a flood of slow heads cannot
//! keep anyone out. Charged connections are capped per identity, and those of users (not
//! admins) leave a reserve of the server's connections to admins and anonymous requests (health
//! checks). Streams (spikes, lab events) are capped per identity too.

use std::collections::{BTreeMap, HashMap};
use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the server's clients may hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HttpLimits {
    /// Longest wait for a request's head: from the connection's start, or from the previous
    /// answer on a kept-alive connection.
    pub header_timeout: Duration,
    /// Connections open at once, in all.
    pub max_connections: usize,
    /// Of `max_connections`, those users' connections may not take: left to admins and to
    /// anonymous requests (health checks).
    pub reserved_connections: usize,
    /// Anonymous connections (no authenticated request yet) open at once.
    pub max_anonymous: usize,
    /// Anonymous connections open at once from one peer address.
    pub max_anonymous_per_peer: usize,
    /// Connections charged to one user at once.
    pub max_connections_per_user: usize,
    /// Streams (spikes, lab events) one user holds open at once.
    pub max_streams_per_user: usize,
    /// A connection whose client takes nothing of what it is sent for this long is broken off,
    /// with the answer or stream it carries.
    pub stream_stall: Duration,
}

impl Default for HttpLimits {
    fn default() -> Self {
        HttpLimits {
            header_timeout: Duration::from_secs(10),
            max_connections: 1024,
            reserved_connections: 64,
            max_anonymous: 256,
            max_anonymous_per_peer: 64,
            max_connections_per_user: 64,
            max_streams_per_user: 16,
            stream_stall: Duration::from_secs(60),
        }
    }
}

/// A limit a caller reached, by its configuration key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reached {
    /// `http_max_connections_per_user`.
    ConnectionsPerUser(usize),
    /// `http_max_connections` less `http_reserved_connections`: users' connections in all.
    UsersConnections(usize),
    /// `http_max_streams_per_user`.
    StreamsPerUser(usize),
}

impl Reached {
    /// The configuration key of the limit.
    pub fn key(self) -> &'static str {
        match self {
            Reached::ConnectionsPerUser(_) => "http_max_connections_per_user",
            Reached::UsersConnections(_) => "http_max_connections",
            Reached::StreamsPerUser(_) => "http_max_streams_per_user",
        }
    }

    /// What the caller is told.
    pub fn message(self) -> String {
        match self {
            Reached::ConnectionsPerUser(n) => {
                format!("you hold {n} connections to this service, as many as a user may: close some")
            }
            Reached::UsersConnections(n) => {
                format!("users hold {n} connections to this service, all it gives users: try again shortly")
            }
            Reached::StreamsPerUser(n) => {
                format!("you hold {n} open streams on this service, as many as a user may: close one first")
            }
        }
    }
}

/// The server's ledger of connections and streams.
#[derive(Debug)]
pub struct Admission {
    limits: HttpLimits,
    ledger: Mutex<Ledger>,
}

#[derive(Debug, Default)]
struct Ledger {
    next: u64,
    connections: HashMap<u64, Entry>,
    anonymous: usize,
    anonymous_of: HashMap<IpAddr, usize>,
    /// Anonymous connections waiting for a request head, by when they began to wait.
    waiting: BTreeMap<u64, u64>,
    /// Connections charged to users (not admins).
    users: usize,
    connections_of: HashMap<String, usize>,
    streams_of: HashMap<String, usize>,
}

#[derive(Debug)]
struct Entry {
    peer: IpAddr,
    /// Its key in `waiting`, while it is anonymous and waits for a head.
    waiting: Option<u64>,
    owner: Option<Owner>,
    close: Arc<tokio::sync::Notify>,
}

#[derive(Debug)]
struct Owner {
    user: String,
    /// Charged to the users' share (not an admin's).
    user_share: bool,
}

impl Ledger {
    fn ticket(&mut self) -> u64 {
        self.next += 1;
        self.next
    }

    /// Close the anonymous connection that has waited longest for a head (of `peer`, if given);
    /// false if none waits.
    fn close_oldest(&mut self, peer: Option<IpAddr>) -> bool {
        let oldest = self
            .waiting
            .values()
            .copied()
            .find(|id| peer.is_none_or(|peer| self.connections.get(id).is_some_and(|e| e.peer == peer)));
        match oldest {
            Some(id) => {
                if let Some(entry) = self.remove(id) {
                    entry.close.notify_one();
                }
                true
            }
            None => false,
        }
    }

    /// Forget connection `id` and what it was counted in.
    fn remove(&mut self, id: u64) -> Option<Entry> {
        let entry = self.connections.remove(&id)?;
        if let Some(key) = entry.waiting {
            self.waiting.remove(&key);
        }
        match &entry.owner {
            None => {
                self.anonymous -= 1;
                decrement(&mut self.anonymous_of, &entry.peer);
            }
            Some(owner) => {
                decrement(&mut self.connections_of, &owner.user);
                if owner.user_share {
                    self.users -= 1;
                }
            }
        }
        Some(entry)
    }
}

fn decrement<K: std::hash::Hash + Eq>(counts: &mut HashMap<K, usize>, key: &K) {
    if let Some(count) = counts.get_mut(key) {
        *count -= 1;
        if *count == 0 {
            counts.remove(key);
        }
    }
}

impl Admission {
    /// A ledger under `limits`.
    pub fn new(limits: HttpLimits) -> Arc<Admission> {
        Arc::new(Admission { limits, ledger: Mutex::new(Ledger::default()) })
    }

    /// The limits it keeps.
    pub fn limits(&self) -> &HttpLimits {
        &self.limits
    }

    fn ledger(&self) -> std::sync::MutexGuard<'_, Ledger> {
        self.ledger.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// A new connection from `peer`, anonymous and waiting for its first head: admitted, making
    /// room by closing the anonymous connections that have waited longest where a budget is
    /// full; `None` where no room can be made (every connection is busy or charged).
    pub fn accept(self: &Arc<Self>, peer: IpAddr) -> Option<Arc<Connection>> {
        let limits = &self.limits;
        let mut ledger = self.ledger();
        let full = |ledger: &Ledger| {
            (ledger.connections.len() >= limits.max_connections || ledger.anonymous >= limits.max_anonymous, {
                ledger.anonymous_of.get(&peer).copied().unwrap_or(0) >= limits.max_anonymous_per_peer
            })
        };
        // The peer's own budget first: a peer with nothing waiting makes no room at others'.
        loop {
            match full(&ledger) {
                (_, true) if !ledger.close_oldest(Some(peer)) => return None,
                (true, false) if !ledger.close_oldest(None) => return None,
                (_, true) | (true, false) => {}
                (false, false) => break,
            }
        }
        let id = ledger.ticket();
        let waiting = ledger.ticket();
        ledger.waiting.insert(waiting, id);
        ledger.anonymous += 1;
        *ledger.anonymous_of.entry(peer).or_default() += 1;
        let close = Arc::new(tokio::sync::Notify::new());
        ledger.connections.insert(id, Entry { peer, waiting: Some(waiting), owner: None, close: close.clone() });
        Some(Arc::new(Connection { id, admission: self.clone(), close }))
    }

    /// A stream for `user` (admins: `None`, not capped), open until the permit goes.
    pub fn stream(self: &Arc<Self>, user: Option<&str>) -> Result<StreamPermit, Reached> {
        let Some(user) = user else { return Ok(StreamPermit { admission: self.clone(), user: None }) };
        let mut ledger = self.ledger();
        let open = ledger.streams_of.entry(user.to_string()).or_default();
        if *open >= self.limits.max_streams_per_user {
            return Err(Reached::StreamsPerUser(*open));
        }
        *open += 1;
        Ok(StreamPermit { admission: self.clone(), user: Some(user.to_string()) })
    }

    /// Connections open now: (in all, anonymous, charged to users).
    pub fn counts(&self) -> (usize, usize, usize) {
        let ledger = self.ledger();
        (ledger.connections.len(), ledger.anonymous, ledger.users)
    }
}

/// One admitted connection; it leaves the ledger when the last handle goes.
#[derive(Debug)]
pub struct Connection {
    id: u64,
    admission: Arc<Admission>,
    close: Arc<tokio::sync::Notify>,
}

impl Connection {
    /// Completes once the connection is to be closed: by the ledger, to make room, or by a
    /// stream whose client took nothing for too long ([`Connection::close`]).
    pub async fn closed(&self) {
        self.close.notified().await;
    }

    /// Ask the server to close the connection now.
    pub fn close(&self) {
        self.close.notify_one();
    }

    /// A request's head arrived: the connection is busy, not waiting, until the guard goes.
    pub fn busy(self: &Arc<Self>) -> Busy {
        let mut ledger = self.admission.ledger();
        if let Some(key) = ledger.connections.get_mut(&self.id).and_then(|e| e.waiting.take()) {
            ledger.waiting.remove(&key);
        }
        Busy(self.clone())
    }

    /// Charge the connection to `user` (an admin's: to no share) if it is anonymous still; a
    /// connection stays charged to its first identity.
    pub fn charge(&self, user: &str, admin: bool) -> Result<(), Reached> {
        let limits = &self.admission.limits;
        let mut ledger = self.admission.ledger();
        let Some(entry) = ledger.connections.get(&self.id) else { return Ok(()) };
        if entry.owner.is_some() {
            return Ok(());
        }
        let peer = entry.peer;
        let held = ledger.connections_of.get(user).copied().unwrap_or(0);
        if !admin {
            if held >= limits.max_connections_per_user {
                return Err(Reached::ConnectionsPerUser(held));
            }
            if ledger.users >= limits.max_connections.saturating_sub(limits.reserved_connections) {
                return Err(Reached::UsersConnections(ledger.users));
            }
            ledger.users += 1;
        }
        ledger.anonymous -= 1;
        decrement(&mut ledger.anonymous_of, &peer);
        *ledger.connections_of.entry(user.to_string()).or_default() += 1;
        // A charged connection is never closed for room.
        let entry = ledger.connections.get_mut(&self.id).expect("looked up above, under the same lock");
        entry.owner = Some(Owner { user: user.to_string(), user_share: !admin });
        if let Some(key) = entry.waiting.take() {
            ledger.waiting.remove(&key);
        }
        Ok(())
    }

    /// The ledger the connection is in.
    pub fn admission(&self) -> &Arc<Admission> {
        &self.admission
    }
}

impl Drop for Connection {
    fn drop(&mut self) {
        self.admission.ledger().remove(self.id);
    }
}

/// A connection serving a request; when it goes, the connection waits for its next head (an
/// anonymous one in the line of those that may be closed for room).
#[derive(Debug)]
pub struct Busy(Arc<Connection>);

impl Drop for Busy {
    fn drop(&mut self) {
        let mut ledger = self.0.admission.ledger();
        let key = ledger.ticket();
        let Some(entry) = ledger.connections.get_mut(&self.0.id) else { return };
        if entry.owner.is_none() && entry.waiting.is_none() {
            entry.waiting = Some(key);
            ledger.waiting.insert(key, self.0.id);
        }
    }
}

/// An open stream of a user, counted until it goes.
#[derive(Debug)]
pub struct StreamPermit {
    admission: Arc<Admission>,
    user: Option<String>,
}

impl Drop for StreamPermit {
    fn drop(&mut self) {
        if let Some(user) = &self.user {
            decrement(&mut self.admission.ledger().streams_of, user);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> HttpLimits {
        HttpLimits {
            max_connections: 10,
            reserved_connections: 2,
            max_anonymous: 6,
            max_anonymous_per_peer: 4,
            max_connections_per_user: 3,
            max_streams_per_user: 2,
            ..HttpLimits::default()
        }
    }

    fn peer(n: u8) -> IpAddr {
        IpAddr::from([10, 0, 0, n])
    }

    #[test]
    fn a_full_anonymous_budget_closes_the_connection_that_waited_longest_first_the_peers_own() {
        let admission = Admission::new(limits());
        let first: Vec<_> = (0..4).map(|_| admission.accept(peer(1)).unwrap()).collect();
        // The peer's fifth closes its oldest; a busy connection is never closed.
        let _busy = first[1].busy();
        let fifth = admission.accept(peer(1)).unwrap();
        assert_eq!(admission.counts(), (4, 4, 0));
        let closed = |c: &Arc<Connection>| !admission.ledger().connections.contains_key(&c.id);
        assert!(closed(&first[0]) && !closed(&first[1]) && !closed(&fifth));
        // Another peer fills the budget in all: the oldest waiting of anyone goes.
        let others: Vec<_> = (0..3).map(|_| admission.accept(peer(2)).unwrap()).collect();
        assert_eq!(admission.counts(), (6, 6, 0));
        assert!(closed(&first[2]) && !closed(&first[1]), "first[1] is busy");
        drop(others);
        assert_eq!(admission.counts(), (3, 3, 0));
    }

    #[test]
    fn charged_connections_are_capped_per_user_and_leave_the_reserve_to_admins() {
        let admission = Admission::new(HttpLimits { max_anonymous: 8, max_anonymous_per_peer: 6, ..limits() });
        let ada: Vec<_> = (0..4).map(|_| admission.accept(peer(1)).unwrap()).collect();
        for connection in &ada[..3] {
            connection.charge("ada", false).unwrap();
        }
        assert_eq!(ada[3].charge("ada", false), Err(Reached::ConnectionsPerUser(3)));
        // A connection stays charged to its first identity.
        ada[0].charge("bob", false).unwrap();
        assert_eq!(admission.counts(), (4, 1, 3));
        let others: Vec<_> = (0..6).map(|_| admission.accept(peer(3)).unwrap()).collect();
        for (connection, user) in others.iter().zip(["bob", "bob", "bob", "cy", "cy"]) {
            connection.charge(user, false).unwrap();
        }
        // Users hold 8 of 10: the other two are the reserve.
        assert_eq!(others[5].charge("dee", false), Err(Reached::UsersConnections(8)));
        others[5].charge("root", true).unwrap();
        assert_eq!(admission.counts(), (10, 1, 8));
        // A full server makes room only by closing a waiting anonymous connection.
        let admin = admission.accept(peer(4)).unwrap();
        assert!(!admission.ledger().connections.contains_key(&ada[3].id));
        let _busy = admin.busy();
        assert!(admission.accept(peer(5)).is_none());
        drop(ada);
        assert_eq!(admission.counts(), (7, 1, 5));
    }

    #[test]
    fn a_peer_with_nothing_waiting_closes_nobody_elses_connection() {
        let admission = Admission::new(HttpLimits { max_anonymous: 3, max_anonymous_per_peer: 2, ..limits() });
        let other = admission.accept(peer(2)).unwrap();
        let mine: Vec<_> = (0..2).map(|_| admission.accept(peer(1)).unwrap()).collect();
        let _busy: Vec<_> = mine.iter().map(super::Connection::busy).collect();
        assert!(admission.accept(peer(1)).is_none());
        assert!(admission.ledger().connections.contains_key(&other.id), "the other peer's connection stays");
        assert_eq!(admission.counts(), (3, 3, 0));
    }

    #[test]
    fn streams_are_capped_per_user_and_counted_until_they_go() {
        let admission = Admission::new(limits());
        let (a, b) = (admission.stream(Some("ada")).unwrap(), admission.stream(Some("ada")).unwrap());
        assert_eq!(admission.stream(Some("ada")).unwrap_err(), Reached::StreamsPerUser(2));
        let _bob = admission.stream(Some("bob")).unwrap();
        let _admin: Vec<_> = (0..5).map(|_| admission.stream(None).unwrap()).collect();
        drop(a);
        let _c = admission.stream(Some("ada")).unwrap();
        drop(b);
        assert!(admission.ledger().streams_of.get("ada") == Some(&1));
    }
}
