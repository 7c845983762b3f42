//! Tiny training runs write exactly the weights, and plan exactly the motions, they did when this test was pinned
//! (commit c78c973, before read-planner was split into planning, training and
//! baselines): a CRC-32 of every weight's bits, in name order, per method and for the
//! experimental options that stay. A refactor that moves training code must not move a
//! bit; a change that means to (a new default, a fix) updates the table and says why.

use read_nets::Preset;
use read_planner::{
    DiffusionPlanner, Method, Model, Observation, Planner, PlannerConfig, RetrievalDatabase,
    synthetic,
};
use read_train::{Experimental, LrSchedule, Progress, TrainConfig, WarmupCosine, train};

fn weights_crc(model: &Model) -> u32 {
    let mut hasher = crc32fast::Hasher::new();
    for (name, tensor) in model.weights.named_tensors().unwrap() {
        hasher.update(name.as_bytes());
        for x in tensor.flatten_all().unwrap().to_vec1::<f32>().unwrap() {
            hasher.update(&x.to_bits().to_le_bytes());
        }
    }
    hasher.finalize()
}

fn tiny_schedule() -> TrainConfig {
    TrainConfig {
        vae_steps: 4,
        steps: 4,
        batch_size: 3,
        seed: 5,
        ..TrainConfig::preset(Preset::Tiny)
    }
}

/// The CRC of the trained weights, and of the plan the model then makes of a training image.
fn trained_crc(config: &PlannerConfig, schedule: &TrainConfig) -> (u32, u32) {
    let set = synthetic::reaching_set(10, [16, 16], 8, 3).unwrap();
    let model = train(&set, config, schedule, None, Progress::Hidden).unwrap();
    let weights = weights_crc(&model);
    let database = RetrievalDatabase::build(&model.weights, &set, &config.retrieval).unwrap();
    let planner = DiffusionPlanner::new(model, database).unwrap();
    let observation = Observation::new(set.image(2).to_vec(), set.image_size()).unwrap();
    let plan = planner.plan(&observation).unwrap();
    let mut hasher = crc32fast::Hasher::new();
    for x in plan.motion.to_flat() {
        hasher.update(&x.to_bits().to_le_bytes());
    }
    (weights, hasher.finalize())
}

#[test]
fn every_method_trains_to_the_pinned_weights() {
    let pinned: [(Method, (u32, u32)); 10] = [
        (Method::Read, (3264799816, 1181630580)),
        (Method::ReadO, (470128987, 1927986466)),
        (Method::ReadL, (2239118334, 1628899889)),
        (Method::R2Diff, (877597929, 1211057880)),
        (Method::Deterministic, (1368775427, 3753026410)),
        (Method::Ddpm, (2238924427, 2845667560)),
        (Method::Vpsde, (883786293, 2200209491)),
        (Method::VpsdeCg, (467090549, 1655890551)),
        (Method::Vinn, (1251512753, 766713422)),
        (Method::DmoEbm, (2214652665, 3701105850)),
    ];
    let got: Vec<(Method, (u32, u32))> = pinned
        .iter()
        .map(|&(method, _)| {
            let config = PlannerConfig::new(method, Preset::Tiny);
            (method, trained_crc(&config, &tiny_schedule()))
        })
        .collect();
    assert_eq!(got, pinned, "the trained weights or plans moved (new CRCs on the left)");
}

#[test]
fn the_experimental_options_that_stay_train_to_the_pinned_weights() {
    let config = PlannerConfig::new(Method::Read, Preset::Tiny);
    let schedule = TrainConfig {
        experimental: Experimental {
            clean_start_fraction: 0.5,
            augment_shift: 1,
            retrieval_loss_weight: 0.3,
            vae_depth_weight: Some(2.0),
            ..Experimental::default()
        },
        vae_kl_weight: Some(0.001),
        ema_decay: Some(0.9),
        schedule: LrSchedule::WarmupCosine(WarmupCosine { warmup_steps: 1, final_fraction: 0.1 }),
        ..tiny_schedule()
    };
    assert_eq!(
        trained_crc(&config, &schedule),
        (1329407219, 216148698),
        "READ with the experiments on"
    );
    let config = PlannerConfig::new(Method::ReadO, Preset::Tiny);
    let experimental =
        Experimental { clean_start_fraction: 0.5, augment_shift: 2, ..Experimental::default() };
    let schedule = TrainConfig { experimental, ..tiny_schedule() };
    assert_eq!(
        trained_crc(&config, &schedule),
        (2938907037, 2654154411),
        "READ-O with clean starts and shifts"
    );
}
