//! Robot-specific parts of the service (helper C fills this in): mapping
//! joint-space demonstrations to task space by forward kinematics.
use lfd_store::RobotBinding;

/// Maps joint-space samples `(t, joint angles in joint_names order)` of
/// demonstration `demo_id` to a `dimension`-D task-space demonstration of the
/// robot bound by `binding` (for 2-D skills: in the table frame).
pub fn joint_samples_to_task(
    binding: &RobotBinding,
    dimension: usize,
    demo_id: &str,
    joint_names: &[String],
    samples: &[(f64, Vec<f64>)],
) -> Result<lfd_learn::Demonstration, String> {
    let _ = (binding, dimension, demo_id, joint_names, samples);
    Err("joint-space demonstrations are not supported yet".into())
}
