use homearm_grasp_ik::grasp::{GraspOptions, cylinder_grasps};
use homearm_grasp_ik::ik::{IkOptions, IkSolver};
use nalgebra::Vector3;
use std::path::Path;
fn main() {
    let cfg = Path::new("config");
    let robot = homearm_urdf::Robot::from_settings(&cfg.join("robot.toml")).unwrap();
    let j3 = Vector3::new(0.0, -0.25, 1.0);
    let bottom = Vector3::new(0.66, -0.02, 0.74);
    let o = GraspOptions::default();
    let (_, cg) = cylinder_grasps(&j3, &bottom, 0.12, &o);
    let q0 = robot.both_arms_at("hang", 0.75).unwrap();
    for group in ["right_arm", "right_arm_with_torso"] {
        let mut chain = robot.group(group).unwrap().clone();
        chain.set_held(&robot.model, &q0);
        let mut ik = IkSolver::new(chain.clone(), IkOptions::default());
        let mut nat = robot.named_config("right_arm", "natural").unwrap().to_vec();
        if chain.dof() == 8 {
            nat.insert(0, 0.0);
        }
        let mut n_ok = 0;
        let mut n_app = 0;
        for g in &cg {
            if let Some(q) = ik.solve(&g.base_from_tool, &nat) {
                n_ok += 1;
                let axis = g.base_from_tool.rotation * Vector3::z();
                let mut here = q.clone();
                let mut ok = true;
                for k in 1..=3 {
                    let mut t = g.base_from_tool;
                    t.translation.vector += axis * (0.02 * k as f64);
                    match ik.descend(&t, here.clone()) {
                        Some(n) => here = n,
                        None => {
                            ok = false;
                            break;
                        }
                    }
                }
                if ok {
                    n_app += 1;
                    if chain.dof() == 8 {
                        println!("  waist {:.2}", q[0]);
                    }
                }
            }
        }
        println!(
            "{group}: {n_ok} of {} poses have IK, {n_app} with the approach",
            cg.len()
        );
    }
}
