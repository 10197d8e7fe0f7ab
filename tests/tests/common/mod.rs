//! Shared by the integration tests of `precut-tests` (a subdirectory: not a test target itself).
#![allow(dead_code)] // each test binary uses its own subset

pub mod alloc;
