//! Embedded ACID backend on redb (issue 4).
