//! Writing random episodes and reading them back: every array, record and batch.

mod common;

use common::*;
use ndarray::{Array2, Array3, Axis};
use proptest::prelude::*;
use read_dataset::{
    BatchOptions, Dataset, DatasetError, DatasetWriter, DepthRange, Episode, ExistingFiles,
    FORMAT_VERSION, Manifest, Order, Remainder, WriterOptions, validate_dir,
};

fn assert_same_episode(dataset: &Dataset, index: usize, episode: &Episode) {
    let view = dataset.episode(index).unwrap();
    assert_eq!(view.index, index);
    assert_eq!(view.rgb, episode.rgb.view());
    assert_eq!(view.depth, episode.depth.view());
    assert_eq!(view.motion, episode.motion.view());
    assert_eq!(view.motion_world, episode.motion_world.view());
    assert_eq!(view.record.seed, episode.seed);
    assert_eq!(view.record.description, episode.description);
    assert_eq!(&view.to_episode(), episode);
}

#[test]
fn random_episodes_round_trip_across_shards() {
    let dir = tempfile::tempdir().unwrap();
    let header = header(WIDTH, HEIGHT, HORIZON);
    let episodes = random_episodes(1, &header, 11);
    let manifest = write(dir.path(), &header, &episodes, 4);
    assert_eq!(manifest.version, FORMAT_VERSION);
    assert_eq!(manifest.count, 11);
    let shard_sizes: Vec<_> =
        manifest.shards.iter().map(|s| (s.first_episode, s.episodes)).collect();
    assert_eq!(shard_sizes, vec![(0, 4), (4, 4), (8, 3)]);
    // Nothing but the dataset's files is left behind: no temporary names.
    let mut files: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "manifest.json",
            "shard-00000.safetensors",
            "shard-00001.safetensors",
            "shard-00002.safetensors"
        ]
    );

    let dataset = Dataset::open(dir.path()).unwrap();
    // The camera's JSON form is a matrix; loading rebuilds a quaternion, exact to rounding.
    let loaded = dataset.manifest().clone();
    let difference = (loaded.camera.world_from_camera.to_homogeneous()
        - header.camera.world_from_camera.to_homogeneous())
    .abs()
    .max();
    assert!(difference < 1e-12, "{difference}");
    assert_eq!(loaded.camera.intrinsics, header.camera.intrinsics);
    assert_eq!(Manifest { camera: manifest.camera, ..loaded }, manifest);
    assert_eq!(dataset.len(), 11);
    for (i, episode) in episodes.iter().enumerate() {
        assert_same_episode(&dataset, i, episode);
    }
    assert!(matches!(
        dataset.episode(11),
        Err(DatasetError::EpisodeOutOfRange { index: 11, count: 11 })
    ));
    let report = validate_dir(dir.path());
    assert!(report.is_valid(), "{:?}", report.problems);
    assert_eq!(report.episodes_checked, 11);
    // The motions parse back into read-motion's types, equal to what was written.
    let view = dataset.episode(3).unwrap();
    assert_eq!(
        view.camera_motion().unwrap().to_flat(),
        episodes[3].motion.iter().copied().collect::<Vec<_>>()
    );
    assert_eq!(view.world_motion().unwrap().len(), HORIZON);
}

#[test]
fn shards_are_standard_safetensors_files() {
    let dir = tempfile::tempdir().unwrap();
    let (manifest, episodes) = small_dataset(dir.path());
    let bytes = std::fs::read(dir.path().join(&manifest.shards[1].file)).unwrap();
    assert_eq!(bytes.len() as u64, manifest.shards[1].bytes);
    assert_eq!(crc32fast::hash(&bytes), manifest.shards[1].crc32);
    let tensors = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let rgb = tensors.tensor("rgb").unwrap();
    assert_eq!(rgb.dtype(), safetensors::Dtype::U8);
    assert_eq!(rgb.shape(), [2, HEIGHT as usize, WIDTH as usize, 3]);
    // Shard 1 holds episodes 2 and 3, row-major.
    let first: Vec<u8> = episodes[2].rgb.iter().copied().collect();
    assert_eq!(&rgb.data()[..first.len()], first.as_slice());
    let motion = tensors.tensor("motion").unwrap();
    assert_eq!(motion.shape(), [2, HORIZON, 10]);
    let u0 = f32::from_le_bytes(motion.data()[..4].try_into().unwrap());
    assert_eq!(u0, episodes[2].motion[[0, 0]]);
}

#[test]
fn batches_visit_every_episode_once_with_the_network_input() {
    let dir = tempfile::tempdir().unwrap();
    let header = header(WIDTH, HEIGHT, HORIZON);
    let episodes = random_episodes(2, &header, 10);
    write(dir.path(), &header, &episodes, 3);
    let dataset = Dataset::open(dir.path()).unwrap();

    let options = BatchOptions {
        batch_size: 4,
        order: Order::Shuffled { seed: 5 },
        remainder: Remainder::Keep,
    };
    let batches: Vec<_> = dataset.batches(&options, 0).unwrap().collect();
    assert_eq!(batches.iter().map(|b| b.indices.len()).collect::<Vec<_>>(), [4, 4, 2]);
    let mut seen: Vec<usize> = batches.iter().flat_map(|b| b.indices.clone()).collect();
    assert_ne!(seen, (0..10).collect::<Vec<_>>(), "a shuffled epoch is not in index order");
    seen.sort_unstable();
    assert_eq!(seen, (0..10).collect::<Vec<_>>());
    for batch in &batches {
        for (k, &i) in batch.indices.iter().enumerate() {
            let view = dataset.episode(i).unwrap();
            assert_eq!(batch.images.index_axis(Axis(0), k), view.network_input());
            assert_eq!(batch.motions.index_axis(Axis(0), k), view.motion);
            assert_eq!(batch.motions_world.index_axis(Axis(0), k), view.motion_world);
        }
    }
    // Same seed and epoch, same batches; another epoch, another order.
    let again: Vec<_> = dataset.batches(&options, 0).unwrap().collect();
    assert_eq!(again, batches);
    let next_epoch: Vec<_> = dataset.batches(&options, 1).unwrap().map(|b| b.indices).collect();
    assert_ne!(next_epoch, batches.iter().map(|b| b.indices.clone()).collect::<Vec<_>>());

    let training = dataset.batches(&BatchOptions::training(4, 5), 0).unwrap();
    assert_eq!(training.len(), 2, "the short last batch is dropped");
    let evaluation: Vec<_> = dataset.batches(&BatchOptions::evaluation(4), 0).unwrap().collect();
    assert_eq!(evaluation[2].indices, [8, 9]);

    let subset: Vec<_> =
        dataset.batches_over(vec![7, 1, 3], &BatchOptions::evaluation(2), 0).unwrap().collect();
    assert_eq!(subset.iter().map(|b| b.indices.clone()).collect::<Vec<_>>(), [vec![7, 1], vec![3]]);
    assert!(matches!(
        dataset.batches_over(vec![10], &BatchOptions::evaluation(2), 0),
        Err(DatasetError::EpisodeOutOfRange { index: 10, .. })
    ));
    assert!(matches!(
        dataset.batches(&BatchOptions::evaluation(0), 0),
        Err(DatasetError::InvalidOptions(_))
    ));
}

#[test]
fn network_input_is_channels_last_unit_rgb_and_clamped_depth() {
    let dir = tempfile::tempdir().unwrap();
    let mut header = header(3, 2, HORIZON);
    header.depth_range = DepthRange { near: 0.5, far: 2.5 };
    let mut episode = random_episodes(3, &header, 1).remove(0);
    // Pixel (row, col): rgb = (10 * row + col, 255, 0); depths below, inside and past the range.
    episode.rgb = Array3::from_shape_fn((2, 3, 3), |(r, c, ch)| match ch {
        0 => (10 * r + c) as u8,
        1 => 255,
        _ => 0,
    });
    episode.depth = Array2::from_shape_vec((2, 3), vec![0.0, 0.5, 1.0, 1.5, 2.5, 9.0]).unwrap();
    write(dir.path(), &header, &[episode], 1);
    let dataset = Dataset::open(dir.path()).unwrap();
    let input = dataset.episode(0).unwrap().network_input();
    assert_eq!(input.dim(), (2, 3, 4));
    assert_eq!(input[[1, 2, 0]], 12.0 / 255.0);
    assert_eq!(input[[0, 1, 0]], 1.0 / 255.0);
    assert_eq!(input[[1, 0, 1]], 1.0);
    assert_eq!(input[[0, 0, 2]], 0.0);
    let depth: Vec<f32> = input.index_axis(Axis(2), 3).iter().copied().collect();
    assert_eq!(depth, [0.0, 0.0, 0.25, 0.5, 1.0, 1.0]);
    // Flat, pixel by pixel: the layout the networks take.
    let view = dataset.episode(0).unwrap();
    let flat = view.network_image();
    assert_eq!(flat.len(), 2 * 3 * 4);
    assert_eq!(flat[..4], [0.0, 1.0, 0.0, 0.0]);
    assert_eq!(flat, input.iter().copied().collect::<Vec<_>>());
    // A strided (non-contiguous) destination gives the same numbers as the fast path.
    let mut wide = ndarray::Array3::<f32>::zeros((2, 6, 4));
    view.write_network_input(wide.slice_mut(ndarray::s![.., ..;2, ..]));
    assert_eq!(wide.slice(ndarray::s![.., ..;2, ..]), input);
    // The same normalisation from plain slices (an image from outside a dataset).
    let mut out = vec![0.0; flat.len()];
    read_dataset::write_network_image(
        view.rgb.as_slice().unwrap(),
        view.depth.as_slice().unwrap(),
        header.depth_range,
        &mut out,
    );
    assert_eq!(out, flat);
}

#[test]
fn the_writer_rejects_invalid_episodes_and_stays_usable() {
    let dir = tempfile::tempdir().unwrap();
    let header = header(WIDTH, HEIGHT, HORIZON);
    let good = random_episodes(4, &header, 2);
    let mut writer =
        DatasetWriter::create(dir.path(), header.clone(), WriterOptions::default()).unwrap();
    writer.push(&good[0]).unwrap();

    let mut wrong_shape = good[1].clone();
    wrong_shape.motion = Array2::zeros((HORIZON + 1, 10));
    match writer.push(&wrong_shape) {
        Err(DatasetError::EpisodeShape { episode: 1, tensor: "motion", expected, found }) => {
            assert_eq!(expected, [HORIZON, 10]);
            assert_eq!(found, [HORIZON + 1, 10]);
        }
        other => panic!("{other:?}"),
    }
    let mut nan = good[1].clone();
    nan.motion[[3, 2]] = f32::NAN;
    let error = writer.push(&nan).unwrap_err();
    assert!(
        matches!(error, DatasetError::InvalidMotion { episode: 1, tensor: "motion", .. }),
        "{error}"
    );
    assert!(full(&error).contains("pose 3, field z"), "{error}");
    let mut grip = good[1].clone();
    grip.motion_world[[0, 9]] = 1.5;
    grip.motion[[0, 9]] = 1.5;
    let error = writer.push(&grip).unwrap_err();
    assert!(full(&error).contains("grip"), "{error}");
    let mut moved = good[1].clone();
    moved.motion[[5, 0]] += 0.01;
    assert!(matches!(
        writer.push(&moved),
        Err(DatasetError::FrameMismatch {
            episode: 1,
            pose: 5,
            field: read_motion::PoseField::U,
            ..
        })
    ));
    let mut negative = good[1].clone();
    negative.depth[[4, 7]] = -1.0;
    let error = writer.push(&negative).unwrap_err();
    assert!(error.to_string().contains("row 4, col 7"), "{error}");

    assert_eq!(writer.len(), 1, "rejected episodes leave no trace");
    assert_eq!(writer.push(&good[1]).unwrap(), 1);
    writer.finish().unwrap();
    let dataset = Dataset::open(dir.path()).unwrap();
    assert_same_episode(&dataset, 1, &good[1]);
}

#[test]
fn an_interrupted_build_is_not_a_dataset_and_replace_starts_over() {
    let dir = tempfile::tempdir().unwrap();
    let header = header(WIDTH, HEIGHT, HORIZON);
    let episodes = random_episodes(5, &header, 3);
    let options = WriterOptions { shard_episodes: 1, ..WriterOptions::default() };
    let mut writer = DatasetWriter::create(dir.path(), header.clone(), options).unwrap();
    writer.push(&episodes[0]).unwrap();
    writer.push(&episodes[1]).unwrap();
    drop(writer); // interrupted: two shards on disk, no manifest
    assert!(dir.path().join("shard-00001.safetensors").exists());
    assert!(matches!(Dataset::open(dir.path()), Err(DatasetError::MissingManifest { .. })));

    assert!(matches!(
        DatasetWriter::create(dir.path(), header.clone(), options),
        Err(DatasetError::AlreadyExists { .. })
    ));
    let replace = WriterOptions { existing: ExistingFiles::Replace, ..options };
    let mut writer = DatasetWriter::create(dir.path(), header.clone(), replace).unwrap();
    writer.push(&episodes[2]).unwrap();
    writer.finish().unwrap();
    let dataset = Dataset::open(dir.path()).unwrap();
    assert_eq!(dataset.len(), 1);
    assert_same_episode(&dataset, 0, &episodes[2]);
    assert!(!dir.path().join("shard-00001.safetensors").exists());

    // Replace never deletes files it did not write.
    std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
    assert!(matches!(
        DatasetWriter::create(dir.path(), header.clone(), replace),
        Err(DatasetError::NotADataset { ref file, .. }) if file == "notes.txt"
    ));
    assert!(dir.path().join("notes.txt").exists());

    let empty = tempfile::tempdir().unwrap();
    let writer = DatasetWriter::create(empty.path(), header.clone(), options).unwrap();
    assert!(matches!(writer.finish(), Err(DatasetError::Empty { .. })));
    let zero = WriterOptions { shard_episodes: 0, ..options };
    assert!(matches!(
        DatasetWriter::create(empty.path().join("z"), header, zero),
        Err(DatasetError::InvalidOptions(_))
    ));
}

#[test]
fn a_replacement_interrupted_before_finish_leaves_the_old_dataset_whole() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("split");
    let header = header(WIDTH, HEIGHT, HORIZON);
    let old = random_episodes(6, &header, 2);
    write(&dir, &header, &old, 1);
    let replace = WriterOptions { shard_episodes: 1, existing: ExistingFiles::Replace };
    let new = random_episodes(7, &header, 3);
    let mut writer = DatasetWriter::create(&dir, header.clone(), replace).unwrap();
    writer.push(&new[0]).unwrap();
    writer.push(&new[1]).unwrap();
    drop(writer); // killed half-way: shards written, no finish
    let dataset = Dataset::open(&dir).unwrap();
    assert_eq!(dataset.len(), 2);
    assert_same_episode(&dataset, 1, &old[1]);
    drop(dataset);
    // Completed, the new dataset takes the old one's place, and nothing is left beside it.
    let mut writer = DatasetWriter::create(&dir, header.clone(), replace).unwrap();
    for episode in &new {
        writer.push(episode).unwrap();
    }
    writer.finish().unwrap();
    let dataset = Dataset::open(&dir).unwrap();
    assert_eq!(dataset.len(), 3);
    assert_same_episode(&dataset, 2, &new[2]);
    let beside: Vec<_> =
        std::fs::read_dir(root.path()).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(beside, ["split"]);
}

#[test]
fn push_view_reshards_an_existing_dataset() {
    let source_dir = tempfile::tempdir().unwrap();
    let (_, episodes) = small_dataset(source_dir.path());
    let source = Dataset::open(source_dir.path()).unwrap();
    let target_dir = tempfile::tempdir().unwrap();
    let options = WriterOptions { shard_episodes: 3, ..WriterOptions::default() };
    let mut writer = DatasetWriter::create(target_dir.path(), source.header(), options).unwrap();
    for episode in source.episodes() {
        writer.push_view(&episode).unwrap();
    }
    let manifest = writer.finish().unwrap();
    assert_eq!(manifest.shards.len(), 2);
    let target = Dataset::open(target_dir.path()).unwrap();
    for (i, episode) in episodes.iter().enumerate() {
        assert_same_episode(&target, i, episode);
    }
}

#[test]
fn writing_is_deterministic() {
    let header = header(WIDTH, HEIGHT, HORIZON);
    let episodes = random_episodes(6, &header, 3);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    assert_eq!(write(a.path(), &header, &episodes, 2), write(b.path(), &header, &episodes, 2));
    for file in ["manifest.json", "shard-00000.safetensors", "shard-00001.safetensors"] {
        assert_eq!(
            std::fs::read(a.path().join(file)).unwrap(),
            std::fs::read(b.path().join(file)).unwrap()
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn any_shape_and_shard_size_round_trips(
        width in 2u32..7, height in 2u32..7, horizon in 2usize..6,
        count in 1usize..7, shard_episodes in 1usize..4, seed: u64,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let header = header(width, height, horizon);
        let episodes = random_episodes(seed, &header, count);
        let manifest = write(dir.path(), &header, &episodes, shard_episodes);
        prop_assert_eq!(manifest.shards.len(), count.div_ceil(shard_episodes));
        let dataset = Dataset::open(dir.path()).unwrap();
        prop_assert!(dataset.validate().is_empty());
        for (i, episode) in episodes.iter().enumerate() {
            prop_assert_eq!(&dataset.episode(i).unwrap().to_episode(), episode);
        }
    }
}

#[test]
fn datasets_and_writers_cross_threads() {
    // Training shares one open dataset between data-loading threads; the simulator
    // builds episodes on worker threads and hands them to one writer.
    fn send_sync<T: Send + Sync>() {}
    send_sync::<Dataset>();
    send_sync::<DatasetWriter>();
    send_sync::<Episode>();
    send_sync::<DatasetError>();
}
