//! End-to-end test helpers (placeholder).
