//! The docking-station service: robots upload finished run-log segments over a resumable
//! protocol; stored segments are queued for ingestion in a SQLite job queue drained by a worker
//! pool; a JSON API (with its OpenAPI description) shows robots, runs, segments and jobs.

pub mod api;
pub mod auth;
pub mod db;
pub mod ingest;
pub mod jobs;
pub mod openapi;
pub mod server;
pub mod store;
pub mod upload;
pub mod web;
