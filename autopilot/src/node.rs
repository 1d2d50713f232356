//! I/O shell (next).
