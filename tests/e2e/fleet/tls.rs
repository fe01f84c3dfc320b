//! TLS and mutual TLS of the gRPC server, with certificates made at test time.
use std::time::Duration;

use lfd_proto::v1 as pb;
use lfd_proto::v1::skill_service_client::SkillServiceClient;

use crate::common::test_pki;

async fn tls_list(
    addr: std::net::SocketAddr,
    ca: &str,
    identity: Option<&(String, String)>,
) -> Result<(), String> {
    use tonic::transport::{Certificate, ClientTlsConfig, Identity};
    let mut tls = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(ca))
        .domain_name("localhost");
    if let Some((c, k)) = identity {
        tls = tls.identity(Identity::from_pem(c, k));
    }
    let ch = tonic::transport::Endpoint::from_shared(format!("https://{addr}"))
        .unwrap()
        .tls_config(tls)
        .map_err(|e| e.to_string())?
        .connect_timeout(Duration::from_secs(5))
        .connect()
        .await
        .map_err(|e| format!("connect: {e:?}"))?;
    SkillServiceClient::new(ch)
        .list_skills(pb::ListSkillsRequest::default())
        .await
        .map(|_| ())
        .map_err(|s| format!("rpc: {s:?}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_serves_and_mtls_rejects_clients_without_a_certificate() {
    let dir = tempfile::tempdir().unwrap();
    let pki = test_pki();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let files = lfd_service::tls::TlsFiles {
        cert: write("server.pem", &pki.server.0),
        key: write("server.key", &pki.server.1),
        client_ca: None,
    };
    let open = |n: &str| {
        let p = dir.path().join(n);
        async move { lfd_service::open_store(p.to_str().unwrap()).await.unwrap() }
    };
    // TLS only.
    let tls_only = lfd_service::spawn(
        lfd_service::ServerConfig {
            tls: Some(files.clone()),
            ..lfd_service::ServerConfig::ephemeral()
        },
        open("a.redb").await,
    )
    .await
    .unwrap();
    tls_list(tls_only.addr(), &pki.ca, None).await.unwrap();
    // A plaintext client cannot talk to a TLS server.
    let plain = async {
        let ch = tonic::transport::Endpoint::from_shared(tls_only.url())
            .unwrap()
            .connect()
            .await
            .map_err(|e| e.to_string())?;
        SkillServiceClient::new(ch)
            .list_skills(pb::ListSkillsRequest::default())
            .await
            .map_err(|e| e.to_string())
    };
    assert!(
        tokio::time::timeout(Duration::from_secs(10), plain)
            .await
            .map(|r| r.is_err())
            .unwrap_or(true)
    );

    // Mutual TLS: a client certificate from the CA is required.
    let mtls = lfd_service::spawn(
        lfd_service::ServerConfig {
            tls: Some(lfd_service::tls::TlsFiles {
                client_ca: Some(write("ca.pem", &pki.ca)),
                ..files
            }),
            ..lfd_service::ServerConfig::ephemeral()
        },
        open("b.redb").await,
    )
    .await
    .unwrap();
    let refused = tls_list(mtls.addr(), &pki.ca, None).await;
    assert!(
        refused.is_err(),
        "mTLS server accepted a client without a certificate"
    );
    tls_list(mtls.addr(), &pki.ca, Some(&pki.client))
        .await
        .unwrap();
    drop((tls_only, mtls));
}

/// Runs `lfd-server health` against `addr` with `args` (and `env`); (exit
/// code, stdout + stderr).
fn health_command(
    addr: std::net::SocketAddr,
    args: &[&str],
    env: &[(&str, &std::path::Path)],
) -> (i32, String) {
    let mut cmd = std::process::Command::new(crate::common::server_binary());
    cmd.args(["health", "--timeout", "5", "--addr", &addr.to_string()])
        .args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().expect("run lfd-server health");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code().unwrap_or(-1), text)
}

#[test]
fn health_command_speaks_tls_and_mtls() {
    let dir = tempfile::tempdir().unwrap();
    let pki = test_pki();
    let other = test_pki();
    let file = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let (cert, key) = (
        file("server.pem", &pki.server.0),
        file("server.key", &pki.server.1),
    );
    let ca = file("ca.pem", &pki.ca);
    let wrong_ca = file("other-ca.pem", &other.ca);
    let (ccert, ckey) = (
        file("client.pem", &pki.client.0),
        file("client.key", &pki.client.1),
    );
    let p = |p: &std::path::PathBuf| p.to_str().unwrap().to_string();

    // TLS server.
    let tls = crate::common::Spawned::start(
        &dir.path().join("a.redb"),
        &["--tls-cert", &p(&cert), "--tls-key", &p(&key)],
    );
    let (code, out) = health_command(tls.addr, &["--tls-ca", &p(&ca)], &[]);
    assert_eq!((code, out.trim()), (0, "SERVING"), "{out}");
    // The container form: the CA from the environment, the name checked is localhost.
    let (code, out) = health_command(
        tls.addr,
        &["--tls-domain", "localhost"],
        &[("LFD_HEALTH_TLS_CA", ca.as_path())],
    );
    assert_eq!(code, 0, "{out}");
    // Plaintext to a TLS server, a wrong CA, a name not in the certificate: all fail.
    let (code, out) = health_command(tls.addr, &[], &[]);
    assert_ne!(
        code, 0,
        "plaintext health check of a TLS server passed: {out}"
    );
    let (code, out) = health_command(tls.addr, &["--tls-ca", &p(&wrong_ca)], &[]);
    assert_ne!(code, 0, "{out}");
    assert!(
        out.contains("certificate") || out.contains("UnknownIssuer"),
        "{out}"
    );
    let (code, out) = health_command(
        tls.addr,
        &["--tls-ca", &p(&ca), "--tls-domain", "db.example"],
        &[],
    );
    assert_ne!(code, 0, "{out}");

    // Mutual TLS server: the client certificate is required.
    let mtls = crate::common::Spawned::start(
        &dir.path().join("b.redb"),
        &[
            "--tls-cert",
            &p(&cert),
            "--tls-key",
            &p(&key),
            "--tls-client-ca",
            &p(&ca),
        ],
    );
    let (code, out) = health_command(mtls.addr, &["--tls-ca", &p(&ca)], &[]);
    assert_ne!(
        code, 0,
        "mTLS server answered a client without a certificate: {out}"
    );
    let (code, out) = health_command(
        mtls.addr,
        &[
            "--tls-ca",
            &p(&ca),
            "--tls-client-cert",
            &p(&ccert),
            "--tls-client-key",
            &p(&ckey),
        ],
        &[],
    );
    assert_eq!((code, out.trim()), (0, "SERVING"), "{out}");
    // A client certificate from another CA is refused.
    let (oc, ok) = (
        file("oc.pem", &other.client.0),
        file("ok.key", &other.client.1),
    );
    let (code, out) = health_command(
        mtls.addr,
        &[
            "--tls-ca",
            &p(&ca),
            "--tls-client-cert",
            &p(&oc),
            "--tls-client-key",
            &p(&ok),
        ],
        &[],
    );
    assert_ne!(code, 0, "{out}");
}
