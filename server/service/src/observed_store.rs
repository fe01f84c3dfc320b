//! A [`SkillStore`] decorator that times every operation: one `store` span
//! per operation (a child of the RPC's span, so traces show the database
//! time) and, with metrics on, the latency histogram and error counter of
//! [`crate::metrics`]. Every method delegates to the wrapped store, so the
//! backends' own behaviour (and their faster overrides) is unchanged.
use std::future::Future;
use std::sync::Arc;
use std::time::Instant;

use async_trait::async_trait;
use lfd_store::{Page, SkillHead, SkillRecord, SkillStore, SkillSummary, StoreError, StoreStats};
use tracing::Instrument;

use crate::metrics::Metrics;

/// Wraps a store with spans and metrics.
pub struct ObservedStore {
    inner: Arc<dyn SkillStore>,
    metrics: Option<Arc<Metrics>>,
}

impl std::fmt::Debug for ObservedStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObservedStore")
            .field("metrics", &self.metrics.is_some())
            .finish_non_exhaustive()
    }
}

impl ObservedStore {
    /// `inner`, observed (metrics recorded when `metrics` is given).
    pub fn wrap(inner: Arc<dyn SkillStore>, metrics: Option<Arc<Metrics>>) -> Arc<dyn SkillStore> {
        Arc::new(Self { inner, metrics })
    }

    /// Runs `f` as operation `op`; `traced` makes a span (not for the
    /// health pings, which are no part of any request).
    async fn observe<T>(
        &self,
        op: &'static str,
        traced: bool,
        f: impl Future<Output = Result<T, StoreError>>,
    ) -> Result<T, StoreError> {
        let span = if traced {
            tracing::info_span!(
                "store",
                otel.name = span_name(op),
                store.operation = op,
                otel.status_code = tracing::field::Empty
            )
        } else {
            tracing::Span::none()
        };
        let t0 = Instant::now();
        let out = f.instrument(span.clone()).await;
        if let Some(m) = &self.metrics {
            m.store_duration
                .with_label_values(&[op])
                .observe(t0.elapsed().as_secs_f64());
            if let Err(e) = &out {
                m.store_errors.with_label_values(&[op, error_kind(e)]).inc();
            }
        }
        if matches!(
            out,
            Err(StoreError::Unavailable(_) | StoreError::Internal(_))
        ) {
            span.record("otel.status_code", "ERROR");
        }
        out
    }
}

/// The exported name of the span of operation `op` (`store.get`, …).
fn span_name(op: &'static str) -> &'static str {
    match op {
        "create" => "store.create",
        "get" => "store.get",
        "list" => "store.list",
        "revisions" => "store.revisions",
        "put" => "store.put",
        "delete" => "store.delete",
        "head" => "store.head",
        "stats" => "store.stats",
        _ => "store",
    }
}

/// The `kind` label of a store error.
pub fn error_kind(e: &StoreError) -> &'static str {
    match e {
        StoreError::NotFound(_) => "not_found",
        StoreError::AlreadyExists(_) => "already_exists",
        StoreError::Aborted { .. } => "aborted",
        StoreError::Unavailable(_) => "unavailable",
        StoreError::Internal(_) => "internal",
        StoreError::InvalidArgument(_) => "invalid_argument",
    }
}

#[async_trait]
impl SkillStore for ObservedStore {
    async fn create(&self, record: SkillRecord) -> Result<SkillRecord, StoreError> {
        self.observe("create", true, self.inner.create(record))
            .await
    }
    async fn get(&self, id: &str, revision: Option<u64>) -> Result<SkillRecord, StoreError> {
        self.observe("get", true, self.inner.get(id, revision))
            .await
    }
    async fn list(
        &self,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<Page<SkillSummary>, StoreError> {
        self.observe("list", true, self.inner.list(page_size, page_token))
            .await
    }
    async fn revisions(
        &self,
        id: &str,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<Page<SkillSummary>, StoreError> {
        self.observe(
            "revisions",
            true,
            self.inner.revisions(id, page_size, page_token),
        )
        .await
    }
    async fn put(
        &self,
        next: SkillRecord,
        expected_etag: Option<&str>,
    ) -> Result<SkillRecord, StoreError> {
        self.observe("put", true, self.inner.put(next, expected_etag))
            .await
    }
    async fn stats(&self) -> Result<StoreStats, StoreError> {
        self.observe("stats", true, self.inner.stats()).await
    }
    async fn delete(&self, id: &str, expected_etag: Option<&str>) -> Result<(), StoreError> {
        self.observe("delete", true, self.inner.delete(id, expected_etag))
            .await
    }
    async fn ping(&self) -> Result<(), StoreError> {
        self.observe("ping", false, self.inner.ping()).await
    }
    async fn head(&self, id: &str) -> Result<SkillHead, StoreError> {
        self.observe("head", true, self.inner.head(id)).await
    }
}
