//! Retrieval without a model: each `by_*` function returns the position (in the gallery slice)
//! of the k-th best gallery frame for one query, with k = 1 the best, or `None` when fewer than
//! k candidates qualify; each `ranked_by_*` (and [`random_order`]) the whole ranking, best
//! first, for measures over the top N (recall).

use geometry::Pose;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

/// Default viewing-direction limit of [`by_pose`].
pub const MAX_VIEW_ANGLE_DEG: f64 = 30.0;

/// The camera's viewing direction (its +z axis) in the world.
pub fn viewing_direction(pose: &Pose) -> Vector3<f64> {
    pose.rotation * Vector3::z()
}

/// The values ordered by key ascending, ties by the second field.
fn ranked<T: Copy>(mut keyed: Vec<(f64, usize, T)>) -> Vec<T> {
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    keyed.into_iter().map(|r| r.2).collect()
}

fn kth<T: Copy>(ranking: &[T], k: usize) -> Option<T> {
    k.checked_sub(1).and_then(|i| ranking.get(i).copied())
}

/// The gallery pose with the k-th nearest camera centre among those whose viewing direction
/// is within `max_angle_deg` of the query's (ties by gallery order).
pub fn by_pose(query: &Pose, gallery: &[Pose], k: usize, max_angle_deg: f64) -> Option<usize> {
    let dir = viewing_direction(query);
    let cos_max = max_angle_deg.to_radians().cos();
    let keyed = gallery
        .iter()
        .enumerate()
        .filter(|(_, g)| viewing_direction(g).dot(&dir) >= cos_max)
        .map(|(i, g)| ((g.centre() - query.centre()).norm(), i, i))
        .collect();
    kth(&ranked(keyed), k)
}

/// The gallery frame k-th nearest in time: `gallery_indices[i]` is gallery frame i's position
/// in the sequence, `query_index` the query's (ties: the earlier frame first).
pub fn by_time(query_index: usize, gallery_indices: &[usize], k: usize) -> Option<usize> {
    kth(&ranked_by_time(query_index, gallery_indices), k)
}

/// Every gallery frame, nearest in time first ([`by_time`]'s order).
pub fn ranked_by_time(query_index: usize, gallery_indices: &[usize]) -> Vec<usize> {
    ranked(gallery_indices.iter().enumerate().map(|(i, &g)| (g.abs_diff(query_index) as f64, g, i)).collect())
}

/// A uniformly random gallery frame, reproducible from `seed` and the query's `query_key`
/// (e.g. its index), independent of the order in which queries are processed.
pub fn random(gallery_len: usize, seed: u64, query_key: u64) -> Option<usize> {
    if gallery_len == 0 {
        return None;
    }
    Some(query_rng(seed, query_key).random_range(0..gallery_len))
}

/// A uniformly random order of the gallery frames, reproducible as [`random`]'s pick.
pub fn random_order(gallery_len: usize, seed: u64, query_key: u64) -> Vec<usize> {
    use rand::seq::SliceRandom;
    let mut order: Vec<usize> = (0..gallery_len).collect();
    order.shuffle(&mut query_rng(seed, query_key));
    order
}

fn query_rng(seed: u64, query_key: u64) -> rand_chacha::ChaCha8Rng {
    rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ query_key.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// The gallery frame with the k-th highest score (higher is better; NaN is skipped; ties by
/// gallery order).
pub fn by_score(scores: &[f32], k: usize) -> Option<usize> {
    kth(&ranked_by_score(scores), k)
}

/// The gallery frames with a score, highest first ([`by_score`]'s order).
pub fn ranked_by_score(scores: &[f32]) -> Vec<usize> {
    ranked(
        scores.iter().enumerate().filter(|(_, s)| !s.is_nan()).map(|(i, &s)| (-(s as f64), i, i)).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn pose(yaw_deg: f64, x: f64) -> Pose {
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_deg.to_radians()).into_inner();
        Pose::new(r, Vector3::new(x, 0.0, 0.0)).unwrap()
    }

    #[test]
    fn pose_retrieval_skips_turned_cameras() {
        let q = pose(0.0, 0.0);
        let gallery = [pose(90.0, 0.01), pose(10.0, 0.5), pose(-20.0, 0.2), pose(29.0, 1.0)];
        assert_eq!(by_pose(&q, &gallery, 1, 30.0), Some(2));
        assert_eq!(by_pose(&q, &gallery, 2, 30.0), Some(1));
        assert_eq!(by_pose(&q, &gallery, 3, 30.0), Some(3));
        assert_eq!(by_pose(&q, &gallery, 4, 30.0), None);
        assert_eq!(by_pose(&q, &gallery, 0, 30.0), None);
    }

    #[test]
    fn time_score_and_random() {
        assert_eq!(by_time(203, &[0, 1, 199, 250, 300], 1), Some(2));
        assert_eq!(by_time(203, &[0, 1, 199, 250, 300], 2), Some(3));
        assert_eq!(by_score(&[0.1, f32::NAN, 0.9, 0.5], 1), Some(2));
        assert_eq!(by_score(&[0.1, f32::NAN, 0.9, 0.5], 2), Some(3));
        assert_eq!(by_score(&[f32::NAN], 1), None);
        let a = random(600, 7, 3);
        assert_eq!(a, random(600, 7, 3));
        assert!(a.unwrap() < 600);
        assert_eq!(random(0, 7, 3), None);
        let picks: std::collections::HashSet<_> = (0..50).filter_map(|q| random(600, 7, q)).collect();
        assert!(picks.len() > 40);
    }

    #[test]
    fn rankings_list_every_frame_in_the_order_of_the_picks() {
        let gallery = [0, 1, 199, 250, 300];
        assert_eq!(ranked_by_time(203, &gallery), [2, 3, 4, 1, 0]);
        for k in 1..=5 {
            assert_eq!(by_time(203, &gallery, k), Some(ranked_by_time(203, &gallery)[k - 1]));
        }
        assert_eq!(ranked_by_score(&[0.1, f32::NAN, 0.9, 0.5, 0.9]), [2, 4, 3, 0]);
        let order = random_order(600, 7, 3);
        assert_eq!(order, random_order(600, 7, 3));
        assert_ne!(order, random_order(600, 7, 4));
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..600).collect::<Vec<_>>());
        assert!(random_order(0, 7, 3).is_empty());
    }
}
