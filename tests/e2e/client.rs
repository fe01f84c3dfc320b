//! The Rust client helper (`lfd_proto::Client`) against a real server: the
//! verbs a user's program calls, with CSV files from the repository's example.
use crate::common::InProc;
use lfd_proto::client::{Client, obstacle};
use lfd_proto::v1 as pb;
use std::path::PathBuf;
use tonic::Code;

fn example(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/paper-sweep")
        .join(name)
}

#[tokio::test]
async fn rust_client_verbs_over_grpc() {
    let srv = InProc::start().await;
    let mut c = Client::connect(&srv.handle.url()).await.unwrap();
    let s = c
        .create("rust-sweep", 2, "from the Rust client")
        .await
        .unwrap();
    assert_eq!((s.name.as_str(), s.revision), ("skills/rust-sweep", 1));
    let files: Vec<PathBuf> = (1..=3).map(|i| example(&format!("demo-{i}.csv"))).collect();
    let up = c.upload_csv("rust-sweep", &files).await.unwrap();
    assert_eq!(up.demonstrations_received, 3);

    let mut events = 0;
    let trained = c
        .train("rust-sweep", Client::fixed_k(6), |_| events += 1)
        .await
        .unwrap();
    assert!(events > 0, "no progress streamed");
    assert_eq!(trained.state, pb::SkillState::Trained as i32);

    let obstacles = vec![
        obstacle::sphere("o1", [0.06822, 0.08248], 0.01181),
        obstacle::sphere("o2", [0.03334, 0.06309], 0.00889),
        obstacle::sphere("o3", [0.02049, 0.02900], 0.00781),
    ];
    let r = c
        .reproduce("rust-sweep", |q| q.obstacles = obstacles.clone())
        .await
        .unwrap();
    let v = r.verification.clone().unwrap();
    assert!(v.success, "{}", v.reason);
    assert_eq!(r.trajectory.len(), 200);
    assert!(v.min_clearance >= 0.001 - 1e-9, "{}", v.min_clearance);
    // A point tool is planned as one (not as the default 4 mm tool).
    let p = c
        .reproduce("rust-sweep", |q| {
            q.obstacles = obstacles.clone();
            q.tool_radius = Some(0.0);
        })
        .await
        .unwrap();
    assert!(p.verification.as_ref().unwrap().success);
    assert_ne!(p.trajectory, r.trajectory);

    assert!(
        c.list()
            .await
            .unwrap()
            .iter()
            .any(|s| s.name == "skills/rust-sweep")
    );
    let e = c.get("rust-sweep-missing").await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    c.delete("rust-sweep").await.unwrap();
    assert_eq!(
        c.get("rust-sweep").await.unwrap_err().code(),
        Code::NotFound
    );
}
