//! rpf's integration tests, as one test binary: each file of `tests/` is a
//! module here. One binary links once (24 separate ones cost about three
//! minutes of a clean build on two cores), and the test threads keep both
//! cores busy across files instead of waiting for the slowest test of each.
//!
//! Run one file's tests with its module name as the filter, e.g.
//! `cargo test --release --test integration eval_follow::`.

mod common;

mod bad_input;
mod bench_imaging;
mod bench_pipeline;
mod bench_trainer;
mod bench_transport;
mod camera_stream;
mod configs;
mod deploy;
mod doctor;
mod eval_follow;
mod fault_tolerance;
mod follower_replay;
mod follower_watchdog;
mod launch;
mod layout;
mod live_view;
mod malformed_messages;
mod perception_service;
mod pubsub_qos;
mod realtime_follow;
mod recording;
mod reid_service;
mod ros2_velocity;
mod security;
mod tracker_parity;
mod tracker_service;
mod trainer_service;
