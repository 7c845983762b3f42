//! Debug aid: which joint configurations reach a pose (IK from many seeds).
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use read_sim::robot::{IkConfig, Panda, Q_MAX, Q_MIN, READY};

fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let (x, y, z, pitch) = (args[0], args[1], args[2], args[3]);
    let down = Panda.tcp(&READY).rotation.to_rotation_matrix();
    let r = Rotation3::from_axis_angle(&Vector3::y_axis(), -(std::f64::consts::FRAC_PI_2 - pitch))
        * down;
    let target =
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_rotation_matrix(&r));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut found = 0;
    for _ in 0..300 {
        let mut q = [0.0; 7];
        for i in 0..7 {
            q[i] = rng.random_range(Q_MIN[i]..Q_MAX[i]);
        }
        let sol = Panda.inverse(&target, &q, &IkConfig::standard());
        if sol.within(1e-3, 0.01) && found < 12 {
            found += 1;
            println!(
                "{:?}",
                sol.joints.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>()
            );
        }
    }
}
