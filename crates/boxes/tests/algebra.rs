//! Box algebra against independent computations.

use boxes::algebra::{
    gumbel_intersection, gumbel_nbo, hard_log_intersection, hard_nbo, hard_nbo_direct, smooth_nbo, softplus,
    BoxEmbedding, GumbelParams, SIZE_OFFSET,
};
use boxes::bench::SplitMix64;

fn random_box(rng: &mut SplitMix64, dim: usize, spread: f64) -> BoxEmbedding {
    let c: Vec<f32> = (0..dim).map(|_| (spread * rng.normal()) as f32).collect();
    let s: Vec<f32> = (0..dim).map(|_| (0.3 + rng.uniform()) as f32).collect();
    BoxEmbedding::from_center_size(&c, &s).unwrap()
}

/// Share of x's grid cells (cell centres on a fine grid over x) that lie in y.
fn grid_nbo(x: &BoxEmbedding, y: &BoxEmbedding, cells: usize) -> f64 {
    let dim = x.dim();
    let mut inside = 0usize;
    let total = cells.pow(dim as u32);
    for idx in 0..total {
        let mut rest = idx;
        let mut hit = true;
        for d in 0..dim {
            let i = rest % cells;
            rest /= cells;
            let (m, mx) = (f64::from(x.lower()[d]), f64::from(x.upper()[d]));
            let p = m + (i as f64 + 0.5) / cells as f64 * (mx - m);
            if p < f64::from(y.lower()[d]) || p > f64::from(y.upper()[d]) {
                hit = false;
                break;
            }
        }
        inside += usize::from(hit);
    }
    inside as f64 / total as f64
}

#[test]
fn hard_nbo_matches_grid_counting_in_2d_and_3d() {
    let mut rng = SplitMix64::new(1);
    let mut nonzero = 0;
    for (dim, cells) in [(2usize, 400usize), (3, 80)] {
        for _ in 0..20 {
            let (x, y) = (random_box(&mut rng, dim, 0.4), random_box(&mut rng, dim, 0.4));
            let want = grid_nbo(&x, &y, cells);
            let got = hard_nbo(&x, &y).unwrap();
            // Each dimension's boundary cell is off by at most one cell.
            assert!((got - want).abs() <= 1.5 * dim as f64 / cells as f64, "D={dim}: {got} vs grid {want}");
            nonzero += usize::from(want > 0.05 && want < 0.95);
        }
    }
    assert!(nonzero > 10, "the random pairs must exercise partial overlaps");
}

#[test]
fn self_overlap_is_one_and_disjoint_is_zero() {
    let mut rng = SplitMix64::new(2);
    for _ in 0..50 {
        let x = random_box(&mut rng, 32, 1.0);
        assert!((hard_nbo(&x, &x).unwrap() - 1.0).abs() < 1e-12);
    }
    let a = BoxEmbedding::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    let b = BoxEmbedding::new(vec![0.5, 1.5], vec![2.0, 3.0]).unwrap();
    assert_eq!(hard_nbo(&a, &b).unwrap(), 0.0);
    assert_eq!(hard_nbo(&b, &a).unwrap(), 0.0);
    assert!(a.hard_intersection(&b).unwrap().is_none());
    assert_eq!(hard_log_intersection(&a, &b).unwrap(), f64::NEG_INFINITY);
    // Touching boxes: a zero-volume intersection.
    let c = BoxEmbedding::new(vec![1.0, 0.0], vec![2.0, 1.0]).unwrap();
    assert_eq!(hard_nbo(&a, &c).unwrap(), 0.0);
    assert!(a.hard_intersection(&c).unwrap().is_some());
}

#[test]
fn inner_box_is_fully_enclosed_and_outer_sees_the_volume_ratio() {
    let outer = BoxEmbedding::new(vec![0.0, 0.0, 0.0], vec![4.0, 2.0, 1.0]).unwrap();
    let inner = BoxEmbedding::new(vec![1.0, 0.5, 0.25], vec![2.0, 1.5, 0.75]).unwrap();
    assert!((hard_nbo(&inner, &outer).unwrap() - 1.0).abs() < 1e-12);
    let ratio = inner.hard_volume() / outer.hard_volume();
    assert!((ratio - 0.5 / 8.0).abs() < 1e-12);
    assert!((hard_nbo(&outer, &inner).unwrap() - ratio).abs() < 1e-12);
}

#[test]
fn log_space_equals_direct_product_for_small_d_and_survives_underflow() {
    let mut rng = SplitMix64::new(3);
    for dim in 1..=4 {
        for _ in 0..50 {
            let (x, y) = (random_box(&mut rng, dim, 0.3), random_box(&mut rng, dim, 0.3));
            let (a, b) = (hard_nbo(&x, &y).unwrap(), hard_nbo_direct(&x, &y).unwrap());
            assert!((a - b).abs() < 1e-9, "D={dim}: log {a} direct {b}");
        }
    }
    // D = 32 sides of 1e-12: the direct volume underflows to 0 even in f64, log space does not.
    let inner = BoxEmbedding::from_center_size(&[0.0; 32], &[1e-12; 32]).unwrap();
    let outer = BoxEmbedding::from_center_size(&[0.0; 32], &[2e-12; 32]).unwrap();
    assert_eq!(inner.hard_volume(), 0.0);
    assert!((hard_nbo(&inner, &outer).unwrap() - 1.0).abs() < 1e-9);
    let want = 0.5f64.powi(32);
    assert!((hard_nbo(&outer, &inner).unwrap() / want - 1.0).abs() < 1e-5);
}

#[test]
fn smoothed_tends_to_hard_as_rho_grows() {
    let mut rng = SplitMix64::new(4);
    for _ in 0..50 {
        let (x, y) = (random_box(&mut rng, 4, 0.3), random_box(&mut rng, 4, 0.3));
        let hard = hard_nbo(&x, &y).unwrap();
        let e5 = (f64::from(smooth_nbo(&x, &y, 5.0).unwrap()) - hard).abs();
        let e1000 = (f64::from(smooth_nbo(&x, &y, 1000.0).unwrap()) - hard).abs();
        assert!(e1000 < 5e-3, "ρ=1000: {e1000}");
        assert!(e1000 <= e5 + 1e-6, "error must shrink with ρ: {e5} -> {e1000}");
    }
    // Disjoint boxes: the smoothed NBO is small but positive (softplus never reaches 0).
    let a = BoxEmbedding::new(vec![0.0], vec![1.0]).unwrap();
    let b = BoxEmbedding::new(vec![1.5], vec![2.0]).unwrap();
    let s = smooth_nbo(&a, &b, 5.0).unwrap();
    assert!(s > 0.0 && s < 0.02, "{s}");
    assert!(smooth_nbo(&a, &b, 0.0).is_err());
}

#[test]
fn head_construction_matches_released_models() {
    let b = BoxEmbedding::from_head(&[1.0, -2.0], &[0.0, 3.0]).unwrap();
    let s0 = softplus(0.0) + SIZE_OFFSET;
    let s1 = softplus(3.0) + SIZE_OFFSET;
    assert!((b.lower()[0] - (1.0 - s0 / 2.0)).abs() < 1e-6 && (b.upper()[0] - (1.0 + s0 / 2.0)).abs() < 1e-6);
    assert!((b.sides()[1] - s1).abs() < 1e-5);
    assert!((b.center()[1] + 2.0).abs() < 1e-6);
    // A very negative raw size still gives a side of at least the offset.
    let tiny = BoxEmbedding::from_head(&[0.0], &[-50.0]).unwrap();
    assert!(tiny.sides()[0] >= SIZE_OFFSET * 0.999);
}

#[test]
fn invalid_boxes_are_rejected() {
    assert!(BoxEmbedding::new(vec![1.0], vec![0.0]).is_err());
    assert!(BoxEmbedding::new(vec![0.0, 0.0], vec![1.0]).is_err());
    assert!(BoxEmbedding::new(vec![], vec![]).is_err());
    assert!(BoxEmbedding::new(vec![f32::NAN], vec![1.0]).is_err());
    assert!(BoxEmbedding::from_center_size(&[0.0], &[-1.0]).is_err());
    let a = BoxEmbedding::new(vec![0.0], vec![1.0]).unwrap();
    let b = BoxEmbedding::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    assert!(hard_nbo(&a, &b).is_err());
}

#[test]
fn gumbel_boxes_tend_to_hard_boxes_at_low_temperature() {
    let mut rng = SplitMix64::new(5);
    let cold = GumbelParams { beta: 1e-5, volume_temperature: 1e-5 };
    for _ in 0..30 {
        let (x, y) = (random_box(&mut rng, 3, 0.3), random_box(&mut rng, 3, 0.3));
        let (lo, hi) = gumbel_intersection(&x, &y, &cold).unwrap();
        for d in 0..3 {
            let hard_lo = f64::from(x.lower()[d].max(y.lower()[d]));
            let hard_hi = f64::from(x.upper()[d].min(y.upper()[d]));
            assert!(lo[d] >= hard_lo - 1e-9 && lo[d] - hard_lo < 1e-4);
            assert!(hi[d] <= hard_hi + 1e-9 && hard_hi - hi[d] < 1e-4);
        }
        let hard = hard_nbo(&x, &y).unwrap();
        let g = gumbel_nbo(&x, &y, &cold).unwrap();
        assert!((g - hard).abs() < 1e-3, "gumbel {g} hard {hard}");
    }
    // Warm Gumbel intersections are smaller than hard ones (soft max ≥ max, soft min ≤ min),
    // and every value is a valid share.
    let warm = GumbelParams::default();
    let x = BoxEmbedding::new(vec![0.0, 0.0], vec![2.0, 2.0]).unwrap();
    let (lo, hi) = gumbel_intersection(&x, &x, &warm).unwrap();
    assert!(lo[0] > 0.0 && hi[0] < 2.0);
    let g = gumbel_nbo(&x, &x, &warm).unwrap();
    assert!(g > 0.0 && g < 1.0, "{g}");
    assert!(gumbel_nbo(&x, &x, &GumbelParams { beta: 0.0, volume_temperature: 1.0 }).is_err());
}
