//! ropetrick viscous-thread (placeholder; filled by its issue).
