//! ropetrick pattern (placeholder; filled by its issue).
