//! The resumable upload of finished run-log segments (docs/upload-protocol.md).

pub mod routes;
pub mod store;
