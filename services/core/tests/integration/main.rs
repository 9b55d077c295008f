//! The core crate's integration tests: the OpenAPI document against the service, packed board
//! runs, and the store's laws on both backends. One test binary, one module per concern.

mod openapi;
mod packing;
mod store_backends;
