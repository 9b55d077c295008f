//! `s2-core`: the service core that the `s2-gateway` and `s2-sim` programs share — the durable
//! job store, scheduling, the workers and their runners (the board through its transceiver, the
//! CPU twin), and the HTTP and zenoh APIs. See ARCHITECTURE.md for the rooms and their
//! dependency direction.

pub mod auth;
pub mod config;
pub mod error;
pub mod events;
pub mod http;
pub mod limits;
pub mod live;
pub mod metrics;
pub mod program;
pub mod progress;
pub mod quota;
pub mod routing;
pub mod runner;
pub mod scheduler;
pub mod service;
pub mod store;
mod worker;
pub mod zenoh_api;

pub use program::{main_with, run_service, Defaults, ServiceFlags, ZenohFlags};
