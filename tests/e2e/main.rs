//! The end-to-end tests: the real s2gate binaries started as processes and driven as their users
//! drive them. One test binary, one module per concern, so the suite links once.

mod admission;
mod board;
mod browser;
mod cli;
mod hardening;
mod lab;
mod live;
mod model_conformance;
mod rooms;
mod ros;
mod services;
mod sessions;
mod shared_lab;
mod tls_link;
