//! An in-process lfd server on 127.0.0.1:0 with a temporary embedded store
//! (`lfd_service::spawn`), so that `scenario run` without `--server`,
//! `plot --scenario` and `bench` use the very same RPC code path as against a
//! remote server. The store is deleted when the server stops.
use anyhow::{Context, Result};

/// A running in-process server.
pub struct InProcServer {
    /// `http://127.0.0.1:PORT`.
    pub url: String,
    handle: lfd_service::ServerHandle,
    _dir: tempfile::TempDir,
}

impl InProcServer {
    /// Starts the server on a fresh temporary store.
    pub async fn start() -> Result<Self> {
        // Whatever stops it from starting is not the user's input (exit 2).
        Self::try_start()
            .await
            .map_err(|e| crate::exit::ServerFault(format!("{e:#}")).into())
    }

    async fn try_start() -> Result<Self> {
        let dir = tempfile::tempdir()
            .context("cannot create a temporary directory for the embedded store")?;
        let path = dir.path().join("skills.redb");
        let store = lfd_service::open_store(&path.display().to_string())
            .await
            .context("cannot open the temporary embedded store")?;
        let handle = lfd_service::spawn(lfd_service::ServerConfig::ephemeral(), store)
            .await
            .context("cannot start the in-process server")?;
        Ok(Self {
            url: handle.url(),
            handle,
            _dir: dir,
        })
    }
    /// Starts the server on `store` (which outlives it).
    pub async fn start_on(store: std::sync::Arc<dyn lfd_store::SkillStore>) -> Result<Self> {
        let dir = tempfile::tempdir()
            .context("cannot create a temporary directory")
            .map_err(|e| crate::exit::ServerFault(format!("{e:#}")))?;
        let handle = lfd_service::spawn(lfd_service::ServerConfig::ephemeral(), store)
            .await
            .map_err(|e| {
                crate::exit::ServerFault(format!("cannot start the in-process server: {e}"))
            })?;
        Ok(Self {
            url: handle.url(),
            handle,
            _dir: dir,
        })
    }

    /// Stops the server and removes the store.
    pub async fn shutdown(self) {
        let _ = self.handle.shutdown().await;
    }
}
