//! ropetrick jobs (placeholder; filled by its issue).
