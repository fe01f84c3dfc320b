//! PostgreSQL backend: many server replicas on one database.
//!
//! Same semantics as the embedded store: every write makes a new immutable
//! revision; a write whose expected etag (or base revision) is stale is refused
//! with [`StoreError::Aborted`] and changes nothing.
//!
//! # Schema (version 2)
//!
//! Laid out as the `layout` module describes:
//!
//! ```sql
//! lfd_skills(id TEXT COLLATE "C" PRIMARY KEY, latest_revision BIGINT, etag TEXT,
//!            create_time_ms BIGINT, update_time_ms BIGINT,
//!            summary JSONB)                -- of the latest revision: what listings read
//! lfd_skill_revisions(id TEXT COLLATE "C" REFERENCES lfd_skills ON DELETE CASCADE,
//!                     revision BIGINT, etag TEXT, summary JSONB,
//!                     demonstrations_blob TEXT REFERENCES lfd_blobs,
//!                     model_blob TEXT REFERENCES lfd_blobs,
//!                     PRIMARY KEY (id, revision))
//! lfd_blobs(key TEXT COLLATE "C" PRIMARY KEY, bytes BYTEA, refs BIGINT)
//! lfd_schema_migrations(version INT PRIMARY KEY, applied_at TIMESTAMPTZ)
//! ```
//!
//! Migration 2 moves a schema-1 database (`lfd_skill_revisions.record`, a
//! whole JSON record per revision) to this layout in one transaction.
//!
//! # Concurrency
//!
//! A write runs in one transaction that first locks the skill's head row
//! (`SELECT … FOR UPDATE`), compares the etag and base revision, inserts the
//! new revision row and moves the head. Two writers on the same base revision,
//! from any replicas, are serialised by the row lock: the second one sees the
//! moved head and is refused with `Aborted`. No update is lost.
//!
//! # Failures
//!
//! Transient database errors (connection refused or closed, admin/crash
//! shutdown, serialization failure, deadlock, too many connections, pool
//! timeout) are retried with exponential backoff a bounded number of times,
//! then returned as [`StoreError::Unavailable`]. A write whose commit outcome
//! is unknown (the connection died at commit) is retried idempotently: the new
//! etag is chosen before the first attempt, and a retry that finds its own
//! etag already stored reports success instead of writing twice.
//!
//! Connecting never fails because the database is down: [`PostgresStore::connect`]
//! only parses the URL and builds the pool; migrations are applied on first use
//! (or the first [`SkillStore::ping`]), under a transaction-scoped advisory
//! lock so that replicas starting together apply each migration once.

use std::time::Duration;

use async_trait::async_trait;
use deadpool_postgres::{Manager, ManagerConfig, Pool, PoolError, RecyclingMethod, Runtime};
use tokio_postgres::error::SqlState;

use deadpool_postgres::GenericClient;

use crate::layout::{Blob, RevisionRow, assemble, listed, split};
use crate::{
    Page, SkillHead, SkillRecord, SkillStore, SkillSummary, StoreError, StoreStats, new_etag,
    now_ms,
};

/// Key of the advisory lock held while applying migrations (`"lfdmigr"` in ASCII).
const MIGRATION_LOCK_KEY: i64 = 0x006c_6664_6d69_6772;

/// Versioned migrations, applied in order, each once, all pending ones in
/// one transaction: `(version, SQL before the data step, data step, SQL after)`.
const MIGRATIONS: &[(i32, &str, DataStep, &str)] = &[
    (
        1,
        r#"
CREATE TABLE lfd_skills (
    id              TEXT COLLATE "C" PRIMARY KEY,
    latest_revision BIGINT NOT NULL CHECK (latest_revision >= 1),
    etag            TEXT   NOT NULL,
    create_time_ms  BIGINT NOT NULL,
    update_time_ms  BIGINT NOT NULL,
    aliases         JSONB  NOT NULL DEFAULT '{}'::jsonb
);
CREATE TABLE lfd_skill_revisions (
    id       TEXT COLLATE "C" NOT NULL REFERENCES lfd_skills (id) ON DELETE CASCADE,
    revision BIGINT NOT NULL CHECK (revision >= 1),
    etag     TEXT   NOT NULL,
    record   JSONB  NOT NULL,
    PRIMARY KEY (id, revision)
);
"#,
        DataStep::None,
        "",
    ),
    (
        2,
        r#"
CREATE TABLE lfd_blobs (
    key   TEXT COLLATE "C" PRIMARY KEY,
    bytes BYTEA  NOT NULL,
    refs  BIGINT NOT NULL CHECK (refs >= 0)
);
ALTER TABLE lfd_skills ADD COLUMN summary JSONB;
ALTER TABLE lfd_skill_revisions
    ADD COLUMN summary JSONB,
    ADD COLUMN demonstrations_blob TEXT COLLATE "C" REFERENCES lfd_blobs (key),
    ADD COLUMN model_blob TEXT COLLATE "C" REFERENCES lfd_blobs (key);
"#,
        DataStep::SplitRecords,
        r#"
UPDATE lfd_skills SET summary = jsonb_set(summary, '{aliases}', aliases);
ALTER TABLE lfd_skill_revisions DROP COLUMN record,
    ALTER COLUMN summary SET NOT NULL,
    ALTER COLUMN demonstrations_blob SET NOT NULL;
ALTER TABLE lfd_skills DROP COLUMN aliases, ALTER COLUMN summary SET NOT NULL;
"#,
    ),
];

/// A migration's step in Rust, between its two SQL parts.
#[derive(Debug, Clone, Copy, PartialEq)]
enum DataStep {
    None,
    /// Schema 1 -> 2: every whole record into its row and blobs.
    SplitRecords,
}

/// Revisions moved per batch by [`DataStep::SplitRecords`].
const MIGRATION_BATCH: i64 = 64;

/// Tuning of the backend. [`PostgresOptions::default`] suits a server.
#[derive(Debug, Clone)]
pub struct PostgresOptions {
    /// Largest number of pooled connections per replica.
    pub max_connections: usize,
    /// Attempts of one operation on transient errors (at least 1).
    pub max_attempts: u32,
    /// Backoff before the first retry; doubled on each further retry.
    pub initial_backoff: Duration,
    /// Timeout of establishing one connection.
    pub connect_timeout: Duration,
    /// Longest wait for a free pooled connection.
    pub pool_wait_timeout: Duration,
}

impl Default for PostgresOptions {
    fn default() -> Self {
        Self {
            max_connections: 16,
            max_attempts: 5,
            initial_backoff: Duration::from_millis(50),
            connect_timeout: Duration::from_secs(2),
            pool_wait_timeout: Duration::from_secs(5),
        }
    }
}

/// The PostgreSQL skill store. Cheap to share (`Arc`); safe for many callers
/// and many replicas on one database.
pub struct PostgresStore {
    pool: Pool,
    options: PostgresOptions,
    migrated: tokio::sync::OnceCell<()>,
    /// Serialises migration attempts of this replica.
    migrating: tokio::sync::Mutex<()>,
}

impl std::fmt::Debug for PostgresStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PostgresStore")
            .field("options", &self.options)
            .field("migrated", &self.migrated.initialized())
            .finish_non_exhaustive()
    }
}

/// Outcome of one attempt of an operation.
enum OpError {
    /// A final answer (not found, stale etag, …): not retried.
    Store(StoreError),
    /// A database error; retried when transient.
    Db(tokio_postgres::Error),
    /// A pool error; retried when transient.
    Pool(PoolError),
}

impl From<tokio_postgres::Error> for OpError {
    fn from(e: tokio_postgres::Error) -> Self {
        OpError::Db(e)
    }
}
impl From<PoolError> for OpError {
    fn from(e: PoolError) -> Self {
        OpError::Pool(e)
    }
}
impl From<StoreError> for OpError {
    fn from(e: StoreError) -> Self {
        OpError::Store(e)
    }
}

/// Whether a database error is worth retrying (the database may be back soon).
fn is_transient_db(e: &tokio_postgres::Error) -> bool {
    if e.is_closed() {
        return true;
    }
    if let Some(code) = e.code() {
        let c = code.code();
        return c.starts_with("08")
            || *code == SqlState::ADMIN_SHUTDOWN
            || *code == SqlState::CRASH_SHUTDOWN
            || *code == SqlState::CANNOT_CONNECT_NOW
            || *code == SqlState::T_R_SERIALIZATION_FAILURE
            || *code == SqlState::T_R_DEADLOCK_DETECTED
            || *code == SqlState::TOO_MANY_CONNECTIONS;
    }
    match std::error::Error::source(e) {
        None => true, // timeouts, closed streams
        Some(src) => src.is::<std::io::Error>(),
    }
}

fn is_transient(e: &OpError) -> bool {
    match e {
        OpError::Store(_) => false,
        OpError::Db(e) => is_transient_db(e),
        OpError::Pool(PoolError::Backend(e)) => is_transient_db(e),
        OpError::Pool(PoolError::Timeout(_)) | OpError::Pool(PoolError::PostCreateHook(_)) => true,
        OpError::Pool(_) => false,
    }
}

fn describe(e: &OpError) -> String {
    match e {
        OpError::Store(e) => e.to_string(),
        OpError::Db(e) => match e.as_db_error() {
            Some(db) => format!("{} ({})", db.message(), db.code().code()),
            None => format!(
                "{e}: {}",
                std::error::Error::source(e)
                    .map(|s| s.to_string())
                    .unwrap_or_default()
            ),
        },
        OpError::Pool(PoolError::Backend(e)) => {
            format!(
                "{e}: {}",
                std::error::Error::source(e)
                    .map(|s| s.to_string())
                    .unwrap_or_default()
            )
        }
        OpError::Pool(e) => e.to_string(),
    }
}

use crate::token::{bad_token, hex, unhex};

fn encode_summary(summary: &SkillSummary) -> Result<String, StoreError> {
    serde_json::to_string(summary)
        .map_err(|e| StoreError::Internal(format!("cannot encode skill {}: {e}", summary.id)))
}

fn decode_summary(text: &str) -> Result<SkillSummary, StoreError> {
    serde_json::from_str(text)
        .map_err(|e| StoreError::Internal(format!("corrupt skill summary in PostgreSQL: {e}")))
}

/// Columns of a whole revision, in the order [`record_of`] reads them.
const REVISION_COLUMNS: &str =
    "r.summary::text, r.demonstrations_blob, r.model_blob, d.bytes, m.bytes
     FROM lfd_skill_revisions r
     JOIN lfd_blobs d ON d.key = r.demonstrations_blob
     LEFT JOIN lfd_blobs m ON m.key = r.model_blob";

/// A whole revision from a row of [`REVISION_COLUMNS`].
fn record_of(row: &tokio_postgres::Row) -> Result<SkillRecord, StoreError> {
    let stored = RevisionRow {
        summary: decode_summary(row.get(0))?,
        demonstrations_blob: row.get(1),
        model_blob: row.get(2),
    };
    let demos: &[u8] = row.get(3);
    let model: Option<&[u8]> = row.get(4);
    assemble(stored, demos, model)
}

/// Stores a revision's blobs (each once) and counts the new reference.
/// Keys are taken in sorted order, so concurrent writers lock blob rows in
/// the same order.
async fn add_refs(tx: &impl GenericClient, blobs: &mut [Blob]) -> Result<(), OpError> {
    blobs.sort_by(|a, b| a.key.cmp(&b.key));
    for blob in blobs.iter() {
        let bumped = tx
            .execute(
                "UPDATE lfd_blobs SET refs = refs + 1 WHERE key = $1",
                &[&blob.key],
            )
            .await?;
        if bumped == 0 {
            tx.execute(
                "INSERT INTO lfd_blobs (key, bytes, refs) VALUES ($1, $2, 1)
                 ON CONFLICT (key) DO UPDATE SET refs = lfd_blobs.refs + 1",
                &[&blob.key, &blob.bytes],
            )
            .await?;
        }
    }
    Ok(())
}

/// Inserts the row of `record` (revision, etag and times already set) after
/// storing its blobs; returns its summary (for the head).
async fn insert_revision(
    tx: &impl GenericClient,
    record: &SkillRecord,
) -> Result<SkillSummary, OpError> {
    let (row, mut blobs) = split(record)?;
    add_refs(tx, &mut blobs).await?;
    let revision = to_i64(record.revision)?;
    tx.execute(
        "INSERT INTO lfd_skill_revisions (id, revision, etag, summary, demonstrations_blob, model_blob)
         VALUES ($1, $2, $3, $4::text::jsonb, $5, $6)",
        &[
            &record.id,
            &revision,
            &record.etag,
            &encode_summary(&row.summary)?,
            &row.demonstrations_blob,
            &row.model_blob,
        ],
    )
    .await?;
    Ok(record.summary())
}

fn to_i64(rev: u64) -> Result<i64, StoreError> {
    i64::try_from(rev).map_err(|_| StoreError::NotFound(format!("revision {rev}")))
}

/// Bounded exponential backoff over attempts of one operation.
struct Retry<'a> {
    op: &'static str,
    attempt: u32,
    options: &'a PostgresOptions,
}

impl<'a> Retry<'a> {
    fn new(op: &'static str, options: &'a PostgresOptions) -> Self {
        Self {
            op,
            attempt: 0,
            options,
        }
    }

    /// Handles a failed attempt: sleeps and returns `Ok` to try again, or
    /// returns the error to report.
    async fn failed(&mut self, e: OpError) -> Result<(), StoreError> {
        if let OpError::Store(e) = e {
            return Err(e);
        }
        let transient = is_transient(&e);
        self.attempt += 1;
        if transient && self.attempt < self.options.max_attempts.max(1) {
            let backoff = self.options.initial_backoff * 2u32.saturating_pow(self.attempt - 1);
            tracing::debug!(op = self.op, attempt = self.attempt, error = %describe(&e), "transient PostgreSQL error; retrying");
            tokio::time::sleep(backoff).await;
            return Ok(());
        }
        if transient {
            Err(StoreError::Unavailable(format!(
                "PostgreSQL {} failed after {} attempts: {}; check that the database is up and reachable",
                self.op,
                self.attempt,
                describe(&e)
            )))
        } else {
            Err(StoreError::Internal(format!(
                "PostgreSQL {} failed: {}",
                self.op,
                describe(&e)
            )))
        }
    }
}

impl PostgresStore {
    /// Builds the store for a `postgres://user@host:port/db` (or key=value)
    /// connection string. Does not contact the database: an unreachable
    /// database is not an error here (the store reports `Unavailable` and its
    /// `ping` fails until the database is reachable). Fails only on a
    /// malformed URL.
    pub async fn connect(url: &str) -> Result<Self, StoreError> {
        Self::connect_with(url, PostgresOptions::default()).await
    }

    /// [`PostgresStore::connect`] with explicit tuning.
    pub async fn connect_with(url: &str, options: PostgresOptions) -> Result<Self, StoreError> {
        let (url, tls) = crate::postgres_tls::split(url)?;
        let mut pg: tokio_postgres::Config = url.parse().map_err(|e| {
            StoreError::Internal(format!(
                "invalid PostgreSQL URL (expected postgres://user[:password]@host[:port]/database): {e}"
            ))
        })?;
        pg.ssl_mode(tls.ssl_mode());
        pg.connect_timeout(options.connect_timeout);
        if pg.get_application_name().is_none() {
            pg.application_name("lfd-server");
        }
        let manager = Manager::from_config(
            pg,
            crate::postgres_tls::connector(&tls)?,
            ManagerConfig {
                recycling_method: RecyclingMethod::Fast,
            },
        );
        let pool = Pool::builder(manager)
            .max_size(options.max_connections.max(1))
            .wait_timeout(Some(options.pool_wait_timeout))
            .create_timeout(Some(options.connect_timeout))
            .recycle_timeout(Some(options.connect_timeout))
            .runtime(Runtime::Tokio1)
            .build()
            .map_err(|e| StoreError::Internal(format!("cannot build the PostgreSQL pool: {e}")))?;
        let store = Self {
            pool,
            options,
            migrated: tokio::sync::OnceCell::new(),
            migrating: tokio::sync::Mutex::new(()),
        };
        // Best effort: apply migrations now if the database is up.
        if let Err(e) = store.ensure_migrated().await {
            tracing::warn!(error = %e, "PostgreSQL not ready at start-up; will keep retrying");
        }
        Ok(store)
    }

    /// Applies pending migrations once per process (retried on later calls
    /// until it succeeds).
    async fn ensure_migrated(&self) -> Result<(), StoreError> {
        if self.migrated.initialized() {
            return Ok(());
        }
        let _guard = self.migrating.lock().await;
        if self.migrated.initialized() {
            return Ok(());
        }
        let mut retry = Retry::new("migration", &self.options);
        loop {
            match self.try_migrate().await {
                Ok(applied) => {
                    if applied > 0 {
                        tracing::info!(applied, "applied PostgreSQL schema migrations");
                    }
                    let _ = self.migrated.set(());
                    return Ok(());
                }
                // Migration on a down database: one attempt is enough, the caller retries.
                Err(e) if is_transient(&e) => {
                    return Err(StoreError::Unavailable(format!(
                        "PostgreSQL unreachable: {}; check that the database is up and reachable",
                        describe(&e)
                    )));
                }
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn try_migrate(&self) -> Result<usize, OpError> {
        let mut client = self.pool.get().await?;
        let tx = client.transaction().await?;
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK_KEY])
            .await?;
        tx.batch_execute(
            "CREATE TABLE IF NOT EXISTS lfd_schema_migrations (
                 version    INT PRIMARY KEY,
                 applied_at TIMESTAMPTZ NOT NULL DEFAULT now())",
        )
        .await?;
        let done: Vec<i32> = tx
            .query("SELECT version FROM lfd_schema_migrations", &[])
            .await?
            .iter()
            .map(|r| r.get(0))
            .collect();
        let newest = done.iter().copied().max().unwrap_or(0);
        if newest > Self::latest_schema_version() {
            return Err(StoreError::Internal(format!(
                "the database has schema version {newest}, newer than this server's {}; upgrade lfd-server",
                Self::latest_schema_version()
            ))
            .into());
        }
        let mut applied = 0;
        for (version, before, step, after) in MIGRATIONS {
            if done.contains(version) {
                continue;
            }
            tx.batch_execute(before).await?;
            match step {
                DataStep::None => {}
                DataStep::SplitRecords => {
                    let moved = split_records(&tx).await?;
                    tracing::info!(
                        revisions = moved,
                        "moved schema-1 revisions to rows and blobs"
                    );
                }
            }
            tx.batch_execute(after).await?;
            tx.execute(
                "INSERT INTO lfd_schema_migrations (version) VALUES ($1)",
                &[version],
            )
            .await?;
            applied += 1;
        }
        tx.commit().await?;
        Ok(applied)
    }

    /// Schema version applied in the database (highest migration), for tests
    /// and diagnostics.
    pub async fn schema_version(&self) -> Result<i32, StoreError> {
        self.ensure_migrated().await?;
        let mut retry = Retry::new("schema version", &self.options);
        loop {
            let attempt = async {
                let client = self.pool.get().await?;
                let row = client
                    .query_one(
                        "SELECT COALESCE(MAX(version), 0) FROM lfd_schema_migrations",
                        &[],
                    )
                    .await?;
                Ok::<i32, OpError>(row.get(0))
            };
            match attempt.await {
                Ok(v) => return Ok(v),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    /// Highest migration this build knows.
    pub fn latest_schema_version() -> i32 {
        MIGRATIONS.last().map(|m| m.0).unwrap_or(0)
    }

    async fn try_create(
        &self,
        record: &SkillRecord,
        etag: &str,
        retried: bool,
    ) -> Result<SkillRecord, OpError> {
        let mut client = self.pool.get().await?;
        let tx = client.transaction().await?;
        let now = now_ms();
        let mut stored = record.clone();
        stored.revision = 1;
        stored.etag = etag.to_string();
        stored.create_time_ms = now;
        stored.update_time_ms = now;
        let inserted = tx
            .execute(
                "INSERT INTO lfd_skills (id, latest_revision, etag, create_time_ms, update_time_ms, summary)
                 VALUES ($1, 1, $2, $3, $3, $4::text::jsonb) ON CONFLICT (id) DO NOTHING",
                &[&record.id, &etag, &now, &encode_summary(&stored.summary())?],
            )
            .await?;
        if inserted == 0 {
            if retried {
                // An earlier attempt may have committed before its connection died.
                let row = tx
                    .query_opt(
                        &format!(
                            "SELECT {REVISION_COLUMNS} WHERE r.id = $1 AND r.revision = 1 AND r.etag = $2"
                        ),
                        &[&record.id, &etag],
                    )
                    .await?;
                if let Some(row) = row {
                    return Ok(record_of(&row)?);
                }
            }
            return Err(StoreError::AlreadyExists(record.id.clone()).into());
        }
        insert_revision(&tx, &stored).await?;
        tx.commit().await?;
        Ok(stored)
    }

    async fn try_get(&self, id: &str, revision: Option<u64>) -> Result<SkillRecord, OpError> {
        let client = self.pool.get().await?;
        let row = match revision {
            None => {
                client
                    .query_opt(
                        &format!(
                            "SELECT {REVISION_COLUMNS}
                             JOIN lfd_skills s ON s.id = r.id AND s.latest_revision = r.revision
                             WHERE r.id = $1"
                        ),
                        &[&id],
                    )
                    .await?
            }
            Some(rev) => {
                let rev = to_i64(rev)?;
                client
                    .query_opt(
                        &format!("SELECT {REVISION_COLUMNS} WHERE r.id = $1 AND r.revision = $2"),
                        &[&id, &rev],
                    )
                    .await?
            }
        };
        match row {
            Some(row) => Ok(record_of(&row)?),
            None => Err(StoreError::NotFound(match revision {
                None => format!("skill {id}"),
                Some(rev) => format!("revision {rev} of skill {id}"),
            })
            .into()),
        }
    }

    async fn try_head(&self, id: &str) -> Result<SkillHead, OpError> {
        let client = self.pool.get().await?;
        let row = client
            .query_opt("SELECT summary::text FROM lfd_skills WHERE id = $1", &[&id])
            .await?;
        let Some(row) = row else {
            return Err(StoreError::NotFound(format!("skill {id}")).into());
        };
        Ok(SkillHead::of_summary(&decode_summary(row.get(0))?))
    }

    async fn try_list(&self, page_size: usize, after: &str) -> Result<Page<SkillSummary>, OpError> {
        let client = self.pool.get().await?;
        let limit = page_size.max(1) as i64 + 1;
        let rows = client
            .query(
                "SELECT summary::text FROM lfd_skills WHERE id > $1 ORDER BY id LIMIT $2",
                &[&after, &limit],
            )
            .await?;
        let mut items = rows
            .iter()
            .map(|r| decode_summary(r.get(0)))
            .collect::<Result<Vec<_>, _>>()?;
        let next_page_token = if items.len() > page_size.max(1) {
            items.truncate(page_size.max(1));
            items.last().map(|r| format!("s{}", hex(&r.id)))
        } else {
            None
        };
        Ok(Page {
            items,
            next_page_token,
        })
    }

    async fn try_revisions(
        &self,
        id: &str,
        page_size: usize,
        below: i64,
    ) -> Result<Page<SkillSummary>, OpError> {
        let client = self.pool.get().await?;
        let exists = client
            .query_opt("SELECT 1 FROM lfd_skills WHERE id = $1", &[&id])
            .await?;
        if exists.is_none() {
            return Err(StoreError::NotFound(format!("skill {id}")).into());
        }
        let limit = page_size.max(1) as i64 + 1;
        let rows = client
            .query(
                "SELECT r.summary::text, r.demonstrations_blob, r.model_blob, m.bytes
                 FROM lfd_skill_revisions r LEFT JOIN lfd_blobs m ON m.key = r.model_blob
                 WHERE r.id = $1 AND r.revision < $2
                 ORDER BY r.revision DESC LIMIT $3",
                &[&id, &below, &limit],
            )
            .await?;
        let mut items = rows
            .iter()
            .map(|r| {
                let row = RevisionRow {
                    summary: decode_summary(r.get(0))?,
                    demonstrations_blob: r.get(1),
                    model_blob: r.get(2),
                };
                listed(row, r.get(3))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let next_page_token = if items.len() > page_size.max(1) {
            items.truncate(page_size.max(1));
            items.last().map(|r| format!("r{}", r.revision))
        } else {
            None
        };
        Ok(Page {
            items,
            next_page_token,
        })
    }

    async fn try_put(
        &self,
        next: &SkillRecord,
        expected_etag: Option<&str>,
        etag: &str,
        retried: bool,
    ) -> Result<SkillRecord, OpError> {
        let base = to_i64(next.revision)?;
        let mut client = self.pool.get().await?;
        let tx = client.transaction().await?;
        if retried {
            // An earlier attempt may have committed before its connection died.
            let row = tx
                .query_opt(
                    &format!(
                        "SELECT {REVISION_COLUMNS} WHERE r.id = $1 AND r.revision = $2 AND r.etag = $3"
                    ),
                    &[&next.id, &(base + 1), &etag],
                )
                .await?;
            if let Some(row) = row {
                return Ok(record_of(&row)?);
            }
        }
        let head = tx
            .query_opt(
                "SELECT latest_revision, etag, create_time_ms FROM lfd_skills WHERE id = $1 FOR UPDATE",
                &[&next.id],
            )
            .await?;
        let Some(head) = head else {
            return Err(StoreError::NotFound(format!("skill {}", next.id)).into());
        };
        let latest: i64 = head.get(0);
        let current: String = head.get(1);
        let create_time_ms: i64 = head.get(2);
        if let Some(expected) = expected_etag
            && expected != current
        {
            return Err(StoreError::Aborted {
                id: next.id.clone(),
                expected: expected.to_string(),
                current,
            }
            .into());
        }
        if latest != base {
            return Err(StoreError::Aborted {
                id: next.id.clone(),
                expected: format!("revision {base}"),
                current: format!("{current} (revision {latest})"),
            }
            .into());
        }
        let now = now_ms();
        let mut stored = next.clone();
        stored.revision = next.revision + 1;
        stored.etag = etag.to_string();
        stored.create_time_ms = create_time_ms;
        stored.update_time_ms = now;
        let summary = insert_revision(&tx, &stored).await?;
        let moved = tx
            .execute(
                "UPDATE lfd_skills SET latest_revision = $2, etag = $3, update_time_ms = $4,
                     summary = $6::text::jsonb
                 WHERE id = $1 AND latest_revision = $5",
                &[
                    &stored.id,
                    &(base + 1),
                    &etag,
                    &now,
                    &base,
                    &encode_summary(&summary)?,
                ],
            )
            .await?;
        if moved != 1 {
            // Cannot happen under the row lock; refuse rather than lose an update.
            return Err(StoreError::Aborted {
                id: next.id.clone(),
                expected: format!("revision {base}"),
                current: "a newer revision".into(),
            }
            .into());
        }
        tx.commit().await?;
        Ok(stored)
    }

    async fn try_delete(
        &self,
        id: &str,
        expected_etag: Option<&str>,
        retried: bool,
    ) -> Result<(), OpError> {
        let mut client = self.pool.get().await?;
        let tx = client.transaction().await?;
        let head = tx
            .query_opt(
                "SELECT etag FROM lfd_skills WHERE id = $1 FOR UPDATE",
                &[&id],
            )
            .await?;
        let Some(head) = head else {
            if retried {
                // An earlier attempt may have committed before its connection died.
                return Ok(());
            }
            return Err(StoreError::NotFound(format!("skill {id}")).into());
        };
        let current: String = head.get(0);
        if let Some(expected) = expected_etag
            && expected != current
        {
            return Err(StoreError::Aborted {
                id: id.to_string(),
                expected: expected.to_string(),
                current,
            }
            .into());
        }
        // References per blob, in key order (the lock order of writers).
        let refs = tx
            .query(
                "SELECT key, COUNT(*) FROM (
                     SELECT demonstrations_blob AS key FROM lfd_skill_revisions WHERE id = $1
                     UNION ALL
                     SELECT model_blob FROM lfd_skill_revisions WHERE id = $1 AND model_blob IS NOT NULL
                 ) k GROUP BY key ORDER BY key",
                &[&id],
            )
            .await?;
        tx.execute("DELETE FROM lfd_skills WHERE id = $1", &[&id])
            .await?;
        for r in &refs {
            let key: String = r.get(0);
            let n: i64 = r.get(1);
            tx.execute(
                "UPDATE lfd_blobs SET refs = refs - $2 WHERE key = $1",
                &[&key, &n],
            )
            .await?;
        }
        let keys: Vec<String> = refs.iter().map(|r| r.get(0)).collect();
        tx.execute(
            "DELETE FROM lfd_blobs WHERE key = ANY($1) AND refs <= 0",
            &[&keys],
        )
        .await?;
        tx.commit().await?;
        Ok(())
    }

    async fn try_stats(&self) -> Result<StoreStats, OpError> {
        let client = self.pool.get().await?;
        let row = client
            .query_one(
                "SELECT (SELECT COUNT(*) FROM lfd_skills),
                        (SELECT COUNT(*) FROM lfd_skill_revisions),
                        COUNT(*), COALESCE(SUM(octet_length(bytes)), 0)::bigint,
                        pg_database_size(current_database())
                 FROM lfd_blobs",
                &[],
            )
            .await?;
        let n = |i: usize| row.get::<_, i64>(i).max(0) as u64;
        Ok(StoreStats {
            skills: n(0),
            revisions: n(1),
            blobs: n(2),
            blob_bytes: n(3),
            disk_bytes: n(4),
            file_bytes: n(4),
        })
    }
}

/// Migration 2's data step: every schema-1 record into its row and blobs,
/// in batches (keyset pagination, so memory stays at one batch).
async fn split_records(tx: &impl GenericClient) -> Result<u64, OpError> {
    let mut moved = 0;
    let (mut after_id, mut after_rev) = (String::new(), 0i64);
    loop {
        let rows = tx
            .query(
                "SELECT id, revision, record::text FROM lfd_skill_revisions
                 WHERE (id, revision) > ($1, $2) ORDER BY id, revision LIMIT $3",
                &[&after_id, &after_rev, &MIGRATION_BATCH],
            )
            .await?;
        if rows.is_empty() {
            return Ok(moved);
        }
        for row in &rows {
            let (id, revision): (String, i64) = (row.get(0), row.get(1));
            let record: SkillRecord = serde_json::from_str(row.get(2)).map_err(|e| {
                StoreError::Internal(format!(
                    "corrupt schema-1 record of revision {revision} of skill {id} in PostgreSQL: {e}"
                ))
            })?;
            let (stored, mut blobs) = split(&record)?;
            add_refs(tx, &mut blobs).await?;
            tx.execute(
                "UPDATE lfd_skill_revisions SET summary = $3::text::jsonb,
                     demonstrations_blob = $4, model_blob = $5
                 WHERE id = $1 AND revision = $2",
                &[
                    &id,
                    &revision,
                    &encode_summary(&stored.summary)?,
                    &stored.demonstrations_blob,
                    &stored.model_blob,
                ],
            )
            .await?;
            tx.execute(
                "UPDATE lfd_skills SET summary = $2::text::jsonb WHERE id = $1 AND latest_revision = $3",
                &[&id, &encode_summary(&record.summary())?, &revision],
            )
            .await?;
            moved += 1;
            (after_id, after_rev) = (id, revision);
        }
    }
}

#[async_trait]
impl SkillStore for PostgresStore {
    async fn create(&self, record: SkillRecord) -> Result<SkillRecord, StoreError> {
        self.ensure_migrated().await?;
        let etag = new_etag(1);
        let mut retry = Retry::new("create", &self.options);
        loop {
            match self.try_create(&record, &etag, retry.attempt > 0).await {
                Ok(r) => return Ok(r),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn get(&self, id: &str, revision: Option<u64>) -> Result<SkillRecord, StoreError> {
        self.ensure_migrated().await?;
        let mut retry = Retry::new("read", &self.options);
        loop {
            match self.try_get(id, revision).await {
                Ok(r) => return Ok(r),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn list(
        &self,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<Page<SkillSummary>, StoreError> {
        self.ensure_migrated().await?;
        let after = match page_token {
            None | Some("") => String::new(),
            Some(t) => t
                .strip_prefix('s')
                .and_then(unhex)
                .ok_or_else(|| bad_token(t))?,
        };
        let mut retry = Retry::new("list", &self.options);
        loop {
            match self.try_list(page_size, &after).await {
                Ok(r) => return Ok(r),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn revisions(
        &self,
        id: &str,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<Page<SkillSummary>, StoreError> {
        self.ensure_migrated().await?;
        let below = match page_token.filter(|t| !t.is_empty()) {
            None => i64::MAX,
            Some(t) => t
                .strip_prefix('r')
                .and_then(|n| n.parse::<i64>().ok())
                .filter(|n| *n >= 1)
                .ok_or_else(|| bad_token(t))?,
        };
        let mut retry = Retry::new("revision listing", &self.options);
        loop {
            match self.try_revisions(id, page_size, below).await {
                Ok(r) => return Ok(r),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn put(
        &self,
        next: SkillRecord,
        expected_etag: Option<&str>,
    ) -> Result<SkillRecord, StoreError> {
        self.ensure_migrated().await?;
        let etag = new_etag(next.revision.saturating_add(1));
        let mut retry = Retry::new("write", &self.options);
        loop {
            match self
                .try_put(&next, expected_etag, &etag, retry.attempt > 0)
                .await
            {
                Ok(r) => return Ok(r),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn delete(&self, id: &str, expected_etag: Option<&str>) -> Result<(), StoreError> {
        self.ensure_migrated().await?;
        let mut retry = Retry::new("delete", &self.options);
        loop {
            match self.try_delete(id, expected_etag, retry.attempt > 0).await {
                Ok(r) => return Ok(r),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn head(&self, id: &str) -> Result<SkillHead, StoreError> {
        self.ensure_migrated().await?;
        let mut retry = Retry::new("read", &self.options);
        loop {
            match self.try_head(id).await {
                Ok(r) => return Ok(r),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn stats(&self) -> Result<StoreStats, StoreError> {
        self.ensure_migrated().await?;
        let mut retry = Retry::new("stats", &self.options);
        loop {
            match self.try_stats().await {
                Ok(r) => return Ok(r),
                Err(e) => retry.failed(e).await?,
            }
        }
    }

    async fn ping(&self) -> Result<(), StoreError> {
        self.ensure_migrated().await?;
        let attempt = async {
            let client = self.pool.get().await?;
            client.simple_query("SELECT 1").await?;
            Ok::<(), OpError>(())
        };
        attempt.await.map_err(|e| {
            StoreError::Unavailable(format!(
                "PostgreSQL unreachable: {}; check that the database is up and reachable",
                describe(&e)
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn malformed_url_is_rejected_with_the_expected_form() {
        let err = PostgresStore::connect("postgres://[::1").await.unwrap_err();
        assert!(err.to_string().contains("postgres://user"), "{err}");
    }

    #[tokio::test]
    async fn unreachable_database_does_not_fail_connect_but_ping_reports_unavailable() {
        // Port 1 on loopback: nothing listens there.
        let opts = PostgresOptions {
            max_attempts: 2,
            initial_backoff: Duration::from_millis(1),
            ..Default::default()
        };
        let store = PostgresStore::connect_with("postgres://lfd@127.0.0.1:1/lfd", opts)
            .await
            .unwrap();
        assert!(matches!(
            store.ping().await,
            Err(StoreError::Unavailable(_))
        ));
        assert!(matches!(
            store.get("x", None).await,
            Err(StoreError::Unavailable(_))
        ));
    }

    #[test]
    fn migrations_are_numbered_in_order() {
        let versions: Vec<i32> = MIGRATIONS.iter().map(|m| m.0).collect();
        assert_eq!(
            *versions.last().unwrap() as u32,
            crate::SCHEMA_VERSION,
            "the newest migration is the crate's schema version"
        );
        assert!(versions.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(versions[0], 1);
    }
}
