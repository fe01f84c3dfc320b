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
