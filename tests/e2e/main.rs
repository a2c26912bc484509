//! End-to-end tests: one integration-test binary.
