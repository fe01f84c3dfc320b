//! An in-process lfd server on 127.0.0.1:0 with a temporary embedded store,
//! so that `scenario run` without `--server`, `plot --scenario` and `bench`
//! use the very same RPC code path as against a remote server.
use anyhow::Result;

/// A running in-process server.
pub struct InProcServer {
    /// `http://127.0.0.1:PORT`.
    pub url: String,
    _dir: tempfile::TempDir,
}

impl InProcServer {
    /// Starts the server on a fresh temporary store.
    pub async fn start() -> Result<Self> {
        let dir = tempfile::tempdir()?;
        anyhow::bail!("in-process server not available yet ({})", dir.path().display())
    }
    /// Stops the server and removes the store.
    pub async fn shutdown(self) {}
}
