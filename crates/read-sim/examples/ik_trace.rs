//! Debug aid: IK trace of the expert's first proposal for one scene:
//! `cargo run -p read-sim --example ik_trace -- OD 1`.
use read_sim::expert::{expert_rng, propose};
use read_sim::robot::{IkConfig, Panda, Q_MAX, Q_MIN};
use read_sim::scene::Scene;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let task = args.get(1).map(|s| s.parse().expect("task")).unwrap_or(read_sim::task::Task::OD);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let scene = Scene::sample(task, seed, 64).expect("scene");
    let mut rng = expert_rng(&scene);
    let (poses, _) = propose(&scene, &mut rng, 101).expect("propose");
    let mut q = scene.start_joints;
    for (i, p) in poses.iter().enumerate() {
        let target = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::from(p.position.coords),
            nalgebra::UnitQuaternion::from_rotation_matrix(&p.rotation),
        );
        let sol = Panda.inverse(&target, &q, &IkConfig::standard());
        let at_limit: Vec<usize> = (0..7)
            .filter(|&j| sol.joints[j] <= Q_MIN[j] + 1e-6 || sol.joints[j] >= Q_MAX[j] - 1e-6)
            .collect();
        println!(
            "{i:3} p=({:.3},{:.3},{:.3}) err={:.4} ang={:.3} it={} q={:?} limits={at_limit:?}",
            p.position.x,
            p.position.y,
            p.position.z,
            sol.position_error,
            sol.angle_error,
            sol.iterations,
            sol.joints.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>()
        );
        q = sol.joints;
    }
}
