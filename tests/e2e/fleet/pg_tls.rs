//! The PostgreSQL store over TLS: a real PostgreSQL with `ssl = on` and a
//! `pg_hba.conf` that refuses every connection without TLS, a certificate
//! from a CA made at test time, and libpq's `sslmode` semantics:
//! `verify-full` works, a wrong CA or a wrong host name is refused,
//! `verify-ca` ignores the name, `require` encrypts without checking,
//! `disable` is refused by the server. Then a server replica serves on it.
use std::path::Path;
use std::time::Duration;

use lfd_store::postgres::{PostgresOptions, PostgresStore};
use lfd_store::{SkillStore, StoreError};

use super::pg::{PgHarness, PgTls};
use super::store::record;
use super::*;
use crate::common::{connect, create, latest, test_pki, test_pki_for};

fn url(pg: &PgHarness, host: &str, params: &str) -> String {
    format!(
        "postgres://postgres@{host}:{}/postgres?hostaddr=127.0.0.1&{params}",
        pg.port()
    )
}

/// Pings through a store on `url` (two quick attempts); the error text on failure.
async fn ping(url: &str) -> Result<(), String> {
    let opts = PostgresOptions {
        max_attempts: 2,
        initial_backoff: Duration::from_millis(10),
        ..Default::default()
    };
    let store = PostgresStore::connect_with(url, opts)
        .await
        .map_err(|e| format!("connect: {e}"))?;
    store.ping().await.map_err(|e| e.to_string())
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_over_tls_verify_full_works_and_a_wrong_ca_is_refused() {
    // The server's certificate names `localhost` only.
    let pki = test_pki_for(&["localhost"]);
    let tls = PgTls {
        cert: pki.server.0.clone(),
        key: pki.server.1.clone(),
    };
    let Some(pg) = PgHarness::start_with(Some(tls)) else {
        return;
    };
    let files = tempfile::tempdir().unwrap();
    let ca = write(files.path(), "ca.pem", &pki.ca);
    let other_ca = write(files.path(), "other-ca.pem", &test_pki().ca);

    // verify-full: chain to our CA and the name `localhost`.
    let full = url(
        &pg,
        "localhost",
        &format!("sslmode=verify-full&sslrootcert={ca}"),
    );
    ping(&full).await.unwrap();

    // A CA that did not sign the server's certificate: refused.
    let wrong = url(
        &pg,
        "localhost",
        &format!("sslmode=verify-full&sslrootcert={other_ca}"),
    );
    let e = ping(&wrong).await.unwrap_err();
    assert!(
        e.contains("certificate") || e.contains("UnknownIssuer"),
        "a wrong CA must fail the handshake, got: {e}"
    );
    // The right CA, but the host dialled is not the certificate's name.
    let e = ping(&url(
        &pg,
        "127.0.0.1",
        &format!("sslmode=verify-full&sslrootcert={ca}"),
    ))
    .await
    .unwrap_err();
    assert!(
        e.contains("certificate") || e.contains("NotValidForName"),
        "a wrong host name must fail verify-full, got: {e}"
    );
    // verify-ca checks the chain only; require only encrypts.
    ping(&url(
        &pg,
        "127.0.0.1",
        &format!("sslmode=verify-ca&sslrootcert={ca}"),
    ))
    .await
    .unwrap();
    let e = ping(&url(
        &pg,
        "127.0.0.1",
        &format!("sslmode=verify-ca&sslrootcert={other_ca}"),
    ))
    .await
    .unwrap_err();
    assert!(
        e.contains("certificate") || e.contains("UnknownIssuer"),
        "{e}"
    );
    ping(&url(&pg, "127.0.0.1", "sslmode=require"))
        .await
        .unwrap();
    // Without TLS the server refuses (so the connections above were TLS).
    let e = ping(&url(&pg, "127.0.0.1", "sslmode=disable"))
        .await
        .unwrap_err();
    assert!(e.contains("no encryption") || e.contains("pg_hba"), "{e}");

    // The store works over verify-full.
    let opts = PostgresOptions::default();
    let store = PostgresStore::connect_with(&full, opts).await.unwrap();
    let rec = store.create(record("tls")).await.unwrap();
    assert_eq!(store.get("tls", None).await.unwrap(), rec);
    assert!(matches!(
        store.get("nope", None).await,
        Err(StoreError::NotFound(_))
    ));

    // A server replica on the same database, over verify-full.
    let r = replica(&full).await;
    wait_health(&r, SERVING, Duration::from_secs(10)).await;
    let mut c = connect(&r.url()).await;
    create(&mut c, "via-grpc", 2).await;
    assert_eq!(latest(&mut c, "skills/tls").await.etag, rec.etag);
    drop(r);
}
