//! Bearer-token authentication with scopes, on every RPC, over real gRPC.
use std::sync::Arc;

use lfd_proto::v1 as pb;
use lfd_proto::v1::skill_service_client::SkillServiceClient;
use tonic::transport::Channel;

use super::*;
use crate::common::upload_messages;

/// Adds the bearer token (if any) to every request.
type AddToken =
    Box<dyn FnMut(tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> + Send>;

type AuthClient =
    SkillServiceClient<tonic::service::interceptor::InterceptedService<Channel, AddToken>>;

async fn auth_client(url: &str, token: Option<&str>) -> AuthClient {
    let ch = tonic::transport::Endpoint::from_shared(url.to_string())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let header = token.map(|t| {
        format!("Bearer {t}")
            .parse::<tonic::metadata::MetadataValue<_>>()
            .unwrap()
    });
    let f: AddToken = Box::new(move |mut r: tonic::Request<()>| {
        if let Some(h) = &header {
            r.metadata_mut().insert("authorization", h.clone());
        }
        Ok(r)
    });
    SkillServiceClient::with_interceptor(ch, f)
}

fn code<T>(r: Result<T, tonic::Status>) -> tonic::Code {
    r.map(|_| tonic::Code::Ok).unwrap_or_else(|s| s.code())
}

/// Calls every RPC of `lfd.v1.SkillService` once; returns (method, scope needed, code).
async fn call_every_rpc(c: &mut AuthClient) -> Vec<(&'static str, &'static str, tonic::Code)> {
    let n = || "skills/auth-x".to_string();
    vec![
        (
            "GetSkill",
            "read",
            code(
                c.get_skill(pb::GetSkillRequest {
                    name: n(),
                    revision: 0,
                })
                .await,
            ),
        ),
        (
            "ListSkills",
            "read",
            code(c.list_skills(pb::ListSkillsRequest::default()).await),
        ),
        (
            "Reproduce",
            "read",
            code(c.reproduce(reproduce_req(&n(), 0)).await),
        ),
        (
            "ListSkillRevisions",
            "read",
            code(
                c.list_skill_revisions(pb::ListSkillRevisionsRequest {
                    name: n(),
                    ..Default::default()
                })
                .await,
            ),
        ),
        (
            "CreateSkill",
            "write",
            code(
                c.create_skill(pb::CreateSkillRequest {
                    skill_id: "auth-y".into(),
                    skill: Some(pb::Skill {
                        dimension: 2,
                        ..Default::default()
                    }),
                })
                .await,
            ),
        ),
        (
            "UploadDemonstrations",
            "write",
            code(
                c.upload_demonstrations(tokio_stream::iter(upload_messages(
                    &n(),
                    "",
                    &scene().demos,
                    200,
                )))
                .await,
            ),
        ),
        (
            "TrainSkill",
            "write",
            code(
                c.train_skill(pb::TrainSkillRequest {
                    name: n(),
                    ..Default::default()
                })
                .await,
            ),
        ),
        (
            "RollbackSkill",
            "write",
            code(
                c.rollback_skill(pb::RollbackSkillRequest {
                    name: n(),
                    revision: 1,
                    etag: String::new(),
                })
                .await,
            ),
        ),
        (
            "ListDemonstrations",
            "read",
            code(
                c.list_demonstrations(pb::ListDemonstrationsRequest {
                    name: n(),
                    revision: 0,
                })
                .await,
            ),
        ),
        (
            "DeleteDemonstrations",
            "write",
            code(
                c.delete_demonstrations(pb::DeleteDemonstrationsRequest {
                    name: n(),
                    ids: vec!["nobody".into()],
                    etag: String::new(),
                })
                .await,
            ),
        ),
        (
            "DeleteSkill",
            "admin",
            code(
                c.delete_skill(pb::DeleteSkillRequest {
                    name: "skills/auth-gone".into(),
                    etag: String::new(),
                })
                .await,
            ),
        ),
        (
            "SetSkillAlias",
            "admin",
            code(
                c.set_skill_alias(pb::SetSkillAliasRequest {
                    name: n(),
                    alias: "production".into(),
                    revision: 1,
                    etag: String::new(),
                })
                .await,
            ),
        ),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auth_scopes_are_enforced_on_every_rpc() {
    let dir = tempfile::tempdir().unwrap();
    let store = lfd_service::open_store(dir.path().join("s.redb").to_str().unwrap())
        .await
        .unwrap();
    let tokens = format!(
        "reader:read:sha256:{}\nwriter:write:wtok\nroot:admin:atok\n",
        lfd_service::auth::token_sha256_hex("rtok")
    );
    let auth = lfd_service::auth::AuthConfig::parse(&tokens, "test", false).unwrap();
    let config = lfd_service::ServerConfig {
        auth: Some(Arc::new(auth)),
        ..lfd_service::ServerConfig::ephemeral()
    };
    let h = lfd_service::spawn(config, store).await.unwrap();
    let url = h.url();
    // Set up a skill (admin) so that allowed calls reach the handlers.
    let mut root = auth_client(&url, Some("atok")).await;
    root.create_skill(pb::CreateSkillRequest {
        skill_id: "auth-x".into(),
        skill: Some(pb::Skill {
            dimension: 2,
            ..Default::default()
        }),
    })
    .await
    .unwrap();
    let rank = |s: &str| {
        ["read", "write", "admin"]
            .iter()
            .position(|x| *x == s)
            .unwrap()
    };
    for (token, have) in [
        (None, ""),
        (Some("bogus"), ""),
        (Some("rtok"), "read"),
        (Some("wtok"), "write"),
        (Some("atok"), "admin"),
    ] {
        let mut c = auth_client(&url, token).await;
        let results = call_every_rpc(&mut c).await;
        assert_eq!(results.len(), 12);
        for (method, need, got) in results {
            let expected_refusal = if have.is_empty() {
                Some(tonic::Code::Unauthenticated)
            } else if rank(have) < rank(need) {
                Some(tonic::Code::PermissionDenied)
            } else {
                None
            };
            match expected_refusal {
                Some(want) => assert_eq!(got, want, "{method} with token {token:?}"),
                None => assert!(
                    got != tonic::Code::Unauthenticated && got != tonic::Code::PermissionDenied,
                    "{method} with token {token:?} must be allowed, got {got:?}"
                ),
            }
        }
    }
    // Health and reflection stay open.
    assert_eq!(health(&h).await, Some(SERVING));
    drop(h);
}
