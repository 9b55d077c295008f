//! A line for requests that cost the service's CPU (sequence-generator designs, mappings): one
//! at a time per service, first come first served, and at most one of each user in the line, so
//! that a request waits for at most one of each other user's.

use tokio::sync::{Semaphore, SemaphorePermit};

/// One line of costly requests.
pub(super) struct Line {
    /// The users with a request in the line.
    users: std::sync::Mutex<Vec<String>>,
    /// The one turn at the work.
    turn: Semaphore,
}

/// A user's place in a [`Line`]: given back when dropped, also if the request is dropped
/// while it waits.
struct Place {
    line: &'static Line,
    user: String,
}

/// A request's turn at the work: its place and the line's one permit, both given back when
/// dropped. It goes with the work, which runs on if the client goes.
pub(super) struct Turn {
    _place: Place,
    _permit: SemaphorePermit<'static>,
}

impl Line {
    /// An empty line.
    pub(super) const fn new() -> Line {
        Line { users: std::sync::Mutex::new(Vec::new()), turn: Semaphore::const_new(1) }
    }

    /// `user`'s turn, once the requests before it have had theirs; `None` at once if `user` has
    /// a request in the line already.
    pub(super) async fn join(&'static self, user: &str) -> Option<Turn> {
        let place = {
            let mut users = self.users.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            if users.iter().any(|u| u == user) {
                return None;
            }
            users.push(user.to_string());
            Place { line: self, user: user.to_string() }
        };
        let permit = self.turn.acquire().await.ok()?;
        Some(Turn { _place: place, _permit: permit })
    }
}

impl Drop for Place {
    fn drop(&mut self) {
        let mut users = self.line.users.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        users.retain(|u| *u != self.user);
    }
}
