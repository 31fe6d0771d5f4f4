//! The gallery index: every strategy against brute force, on random galleries.

use boxes::bench::{BoxDistribution, SplitMix64};
use boxes::index::{GalleryIndex, Hit, Ranking, Strategy};
use boxes::{hard_nbo, BoxEmbedding, BoxesError};

const STRATEGIES: [Strategy; 5] =
    [Strategy::Flat, Strategy::Filtered, Strategy::Tree, Strategy::Adaptive, Strategy::Auto];

fn rankings() -> Vec<Ranking> {
    vec![
        Ranking::Enclosure,
        Ranking::Concentration,
        Ranking::Symmetric,
        Ranking::Window { enclosure: (0.05, 0.9), concentration: (0.1, 1.0) },
    ]
}

/// Brute force from the index's own per-box scores: sort by score desc, index asc.
fn brute(index: &GalleryIndex, q: &BoxEmbedding, k: usize, ranking: Ranking) -> Vec<Hit> {
    let mut all: Vec<Hit> = (0..index.len())
        .filter_map(|i| {
            let (e, c) = index.scores(q, i).unwrap();
            let score = match ranking {
                Ranking::Enclosure => Some(e),
                Ranking::Concentration => Some(c),
                Ranking::Symmetric => Some(0.5 * (e + c)),
                Ranking::Window { enclosure: (a, b), concentration: (lo, hi) } => {
                    (e >= a && e <= b && c >= lo && c <= hi).then_some(0.5 * (e + c))
                }
            }?;
            Some(Hit { index: i, enclosure: e, concentration: c, score })
        })
        .collect();
    all.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.index.cmp(&b.index)));
    all.truncate(k);
    all
}

fn gallery(dist: &BoxDistribution, n: usize, dim: usize, seed: u64) -> (Vec<BoxEmbedding>, GalleryIndex) {
    let mut rng = SplitMix64::new(seed);
    let boxes: Vec<BoxEmbedding> = (0..n).map(|_| dist.sample(dim, &mut rng)).collect();
    let index = GalleryIndex::new(&boxes).unwrap();
    (boxes, index)
}

fn check_all(index: &GalleryIndex, queries: &[BoxEmbedding], ks: &[usize]) -> usize {
    let mut nonzero = 0;
    for q in queries {
        for ranking in rankings() {
            for &k in ks {
                let want = brute(index, q, k, ranking);
                nonzero += want.iter().filter(|h| h.score > 0.0).count();
                for s in STRATEGIES {
                    let got = index.top_k(q, k, ranking, s).unwrap();
                    assert_eq!(got, want, "N={} k={k} {ranking:?} {s:?}", index.len());
                }
            }
        }
    }
    nonzero
}

#[test]
fn all_strategies_equal_brute_force_on_random_galleries() {
    let clustered = BoxDistribution::default();
    let one_place = BoxDistribution { places: 1, ..BoxDistribution::default() };
    let mut rng = SplitMix64::new(99);
    for (n, dim) in [(1usize, 4usize), (15, 8), (16, 8), (17, 8), (200, 32), (3000, 32), (5000, 13)] {
        for dist in [clustered, one_place] {
            let (_, index) = gallery(&dist, n, dim, n as u64 + dim as u64);
            let queries: Vec<BoxEmbedding> = (0..3).map(|_| dist.sample(dim, &mut rng)).collect();
            let nonzero = check_all(&index, &queries, &[1, 10, n + 5]);
            assert!(nonzero > 0, "N={n}: the galleries must produce positive scores");
        }
    }
}

#[test]
fn index_scores_match_the_algebra() {
    let (boxes, index) = gallery(&BoxDistribution::default(), 300, 32, 5);
    let mut rng = SplitMix64::new(6);
    let q = BoxDistribution::default().sample(32, &mut rng);
    for (i, b) in boxes.iter().enumerate() {
        let (e, c) = index.scores(&q, i).unwrap();
        let (we, wc) = (hard_nbo(&q, b).unwrap(), hard_nbo(b, &q).unwrap());
        assert!((f64::from(e) - we).abs() <= 1e-5 * we.max(1e-30) + 1e-30, "{e} vs {we}");
        assert!((f64::from(c) - wc).abs() <= 1e-5 * wc.max(1e-30) + 1e-30, "{c} vs {wc}");
    }
}

#[test]
fn ties_go_to_the_lower_index() {
    // 40 copies of one box among random ones; the query is that box: 40 ties at 1.0.
    let dist = BoxDistribution { places: 1, ..BoxDistribution::default() };
    let mut rng = SplitMix64::new(7);
    let special = dist.sample(32, &mut rng);
    let mut boxes: Vec<BoxEmbedding> = (0..2000).map(|_| dist.sample(32, &mut rng)).collect();
    let slots: Vec<usize> = (0..40).map(|j| 37 + j * 47).collect();
    for &s in &slots {
        boxes[s] = special.clone();
    }
    let index = GalleryIndex::new(&boxes).unwrap();
    for s in STRATEGIES {
        let hits = index.top_k(&special, 10, Ranking::Symmetric, s).unwrap();
        let got: Vec<usize> = hits.iter().map(|h| h.index).collect();
        assert_eq!(got, slots[..10].to_vec(), "{s:?}");
        assert!(hits.iter().all(|h| h.score == 1.0 && h.enclosure == 1.0 && h.concentration == 1.0));
    }
}

#[test]
fn all_zero_scores_return_the_first_indices() {
    let dist = BoxDistribution::default();
    let (_, index) = gallery(&dist, 3000, 32, 8);
    let far = BoxEmbedding::from_center_size(&[100.0; 32], &[1.0; 32]).unwrap();
    for s in STRATEGIES {
        let hits = index.top_k(&far, 5, Ranking::Enclosure, s).unwrap();
        assert_eq!(hits.iter().map(|h| h.index).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4], "{s:?}");
        assert!(hits.iter().all(|h| h.score == 0.0));
        // A window that needs overlap finds nothing.
        let w = Ranking::Window { enclosure: (0.1, 1.0), concentration: (0.0, 1.0) };
        assert!(index.top_k(&far, 5, w, s).unwrap().is_empty());
    }
}

#[test]
fn window_results_lie_inside_the_window() {
    let dist = BoxDistribution { places: 1, ..BoxDistribution::default() };
    let (_, index) = gallery(&dist, 2000, 32, 9);
    let mut rng = SplitMix64::new(10);
    let q = dist.sample(32, &mut rng);
    let w = Ranking::Window { enclosure: (0.1, 0.3), concentration: (0.05, 0.4) };
    let hits = index.top_k(&q, 2000, w, Strategy::Auto).unwrap();
    let all = index.top_k(&q, 2000, Ranking::Symmetric, Strategy::Flat).unwrap();
    let inside = |h: &Hit| (0.1..=0.3).contains(&h.enclosure) && (0.05..=0.4).contains(&h.concentration);
    assert!(!hits.is_empty() && hits.len() < all.len());
    assert!(hits.iter().all(inside));
    assert_eq!(hits.len(), all.iter().filter(|h| inside(h)).count());
    let bad = Ranking::Window { enclosure: (0.6, 0.2), concentration: (0.0, 1.0) };
    assert!(index.top_k(&q, 3, bad, Strategy::Flat).is_err());
}

#[test]
fn bad_input_is_an_error() {
    assert!(matches!(GalleryIndex::new(&[]), Err(BoxesError::EmptyGallery)));
    assert!(matches!(GalleryIndex::from_corners(4, &[], &[]), Err(BoxesError::EmptyGallery)));
    let (_, index) = gallery(&BoxDistribution::default(), 50, 8, 11);
    let q = BoxEmbedding::from_center_size(&[0.0; 8], &[1.0; 8]).unwrap();
    assert!(matches!(index.top_k(&q, 0, Ranking::Enclosure, Strategy::Auto), Err(BoxesError::ZeroK)));
    let q4 = BoxEmbedding::from_center_size(&[0.0; 4], &[1.0; 4]).unwrap();
    assert!(matches!(
        index.top_k(&q4, 1, Ranking::Enclosure, Strategy::Auto),
        Err(BoxesError::DimensionMismatch { .. })
    ));
    let flat = BoxEmbedding::new(vec![0.0; 8], vec![0.0; 8]).unwrap();
    assert!(index.top_k(&flat, 1, Ranking::Enclosure, Strategy::Flat).is_err());
    // Gallery boxes need positive sides (concentration divides by them).
    assert!(GalleryIndex::from_corners(2, &[0.0, 0.0], &[1.0, 0.0]).is_err());
    assert!(GalleryIndex::from_corners(2, &[0.0, 0.0, 1.0], &[1.0, 1.0, 2.0]).is_err());
    assert!(index.scores(&q, 50).is_err());
}

#[test]
fn auto_resolves_to_a_concrete_strategy() {
    let (_, small) = gallery(&BoxDistribution::default(), 100, 8, 12);
    assert_eq!(small.resolve(Strategy::Auto), Strategy::Flat);
    let (_, medium) = gallery(&BoxDistribution::default(), 5000, 8, 13);
    assert_eq!(medium.resolve(Strategy::Auto), Strategy::Flat);
    let (_, large) = gallery(&BoxDistribution::default(), 300_000, 2, 13);
    assert_eq!(large.resolve(Strategy::Auto), Strategy::Adaptive);
    assert_eq!(medium.resolve(Strategy::Filtered), Strategy::Filtered);
}
