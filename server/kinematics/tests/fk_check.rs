//! Forward kinematics against `sawyer_fk_check.json` (three independent
//! implementations agree to 1e-9): 1e-6 m in position, 1e-6 in the quaternion.
use lfd_kinematics::sawyer;

#[test]
fn sawyer_fk_matches_reference_vectors() {
    let text = include_str!("data/sawyer_fk_check.json");
    let v: serde_json::Value = serde_json::from_str(text).unwrap();
    let chain = sawyer::chain(v["tip_frame"].as_str().unwrap()).unwrap();
    let names: Vec<String> = v["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap().to_string())
        .collect();
    assert_eq!(chain.joint_names(), names);
    let cases = v["cases"].as_array().unwrap();
    assert!(cases.len() >= 5);
    for case in cases {
        let q: Vec<f64> = case["joint_positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let p: Vec<f64> = case["right_hand_position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let quat: Vec<f64> = case["right_hand_quaternion_xyzw"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let tip = chain.fk(&q).unwrap();
        let t = tip.translation.vector;
        for i in 0..3 {
            assert!(
                (t[i] - p[i]).abs() < 1e-6,
                "{}: position[{i}] {} vs {}",
                case["name"],
                t[i],
                p[i]
            );
        }
        let r = tip.rotation;
        let mut got = [r.i, r.j, r.k, r.w];
        if got[3] < 0.0 {
            got.iter_mut().for_each(|x| *x = -*x);
        }
        for i in 0..4 {
            assert!(
                (got[i] - quat[i]).abs() < 1e-6,
                "{}: quat[{i}] {} vs {}",
                case["name"],
                got[i],
                quat[i]
            );
        }
        let m = tip.to_homogeneous();
        let rows = case["right_hand_matrix_row_major"].as_array().unwrap();
        for r in 0..4 {
            for c in 0..4 {
                let e = rows[r][c].as_f64().unwrap();
                assert!(
                    (m[(r, c)] - e).abs() < 1e-6,
                    "{}: m[{r}{c}] {} vs {e}",
                    case["name"],
                    m[(r, c)]
                );
            }
        }
    }
}
