//! PostgreSQL backend (issue 7).
