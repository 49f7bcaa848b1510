//! ropetrick worker (placeholder; filled by its issue).
