//! Motion-space neighbours against brute force on a database large enough to exercise the
//! blocked, chunked scan, with planted duplicates.

use read_retrieval::{ClusteredGaussian, MotionIndex, Neighbour};

#[test]
fn neighbours_match_brute_force_and_exclude_only_the_query() {
    let dim = 45;
    let n = 2500;
    let mut features = ClusteredGaussian::new(dim, 20, 0.05, 5).sample(n, 0);
    // Entry 10 duplicates entry 3 and entry 2000 duplicates entry 1999.
    for (copy, of) in [(10usize, 3usize), (2000, 1999)] {
        let row = features[of * dim..(of + 1) * dim].to_vec();
        features[copy * dim..(copy + 1) * dim].copy_from_slice(&row);
    }
    let k = 6;
    let index = MotionIndex::build(&features, dim, k).unwrap();
    assert_eq!(index.len(), n);
    for i in (0..n).step_by(97).chain([3, 10, 1999, 2000]) {
        let query = &features[i * dim..(i + 1) * dim];
        let mut all: Vec<Neighbour> = (0..n)
            .filter(|&j| j != i)
            .map(|j| {
                let row = &features[j * dim..(j + 1) * dim];
                let d = query.iter().zip(row).map(|(a, b)| f64::from(a - b).powi(2)).sum::<f64>();
                Neighbour { index: j, distance: d.sqrt() as f32 }
            })
            .collect();
        all.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.index.cmp(&b.index)));
        let got = index.neighbours(i).unwrap();
        assert!(!got.contains(&(i as u32)), "entry {i} is its own neighbour");
        let want: Vec<u32> = all[..k].iter().map(|n| n.index as u32).collect();
        assert_eq!(got, want.as_slice(), "entry {i}");
        for (d, w) in index.neighbour_distances(i).unwrap().iter().zip(&all) {
            assert!((d - w.distance).abs() <= 1e-4 * w.distance.max(1.0));
        }
    }
    // Duplicates find each other at distance zero.
    assert_eq!(index.neighbours(3).unwrap()[0], 10);
    assert_eq!(index.neighbours(10).unwrap()[0], 3);
    assert_eq!(index.neighbour_distances(2000).unwrap()[0], 0.0);
}
