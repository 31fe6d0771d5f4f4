//! What `bench overlap` measures: NSO per pair by each neighbour search on the same pairs of
//! a scene's frames (sampled and full-resolution clouds), the cost of the clouds and indexes,
//! and the other overlap measures, each checked against the others' results; and SciPy's
//! cKDTree on the same full-resolution clouds ([`scipy_baseline`]), as the baseline.

use std::time::Instant;

use geometry::{
    directed_overlap, pair_overlap, BruteForce, Camera, CloudOptions, DepthMap, KdTree, NormalSupport,
    NsoParams, PairOverlap, PixelIndex, PointSampling, Radius, SurfaceCloud, VoxelGrid,
};

use crate::error::{Result, ScenesError};
use crate::{Measure, Scene};

/// Milliseconds per item of `f` over `items`, and its results.
pub fn time_per<T, R>(items: &[T], mut f: impl FnMut(&T) -> R) -> (f64, Vec<R>) {
    let start = Instant::now();
    let out: Vec<R> = items.iter().map(&mut f).collect();
    (1e3 * start.elapsed().as_secs_f64() / items.len().max(1) as f64, out)
}

/// A frame's depth map and camera.
type DepthFrame = (DepthMap, Camera);

/// The benchmark's pairs, read: depth maps and sampled clouds.
#[derive(Debug)]
pub struct PreparedPairs {
    /// (a, b) frame indexes of the scene.
    pub pairs: Vec<(usize, usize)>,
    depths: Vec<(DepthFrame, DepthFrame)>,
    sampled: Vec<(SurfaceCloud, SurfaceCloud)>,
    /// Measured points per frame of the sampled clouds.
    pub points: usize,
    /// Pairs the distance matrix is timed on (it is slow).
    brute_pairs: usize,
    /// The normals, as the overlap job estimates them by default.
    pub support: NormalSupport,
    /// The metric default radius (the voxel grid's cell and SciPy's radius).
    pub radius: f32,
}

/// The full-resolution clouds of the pairs and what building them took.
#[derive(Debug)]
pub struct FullClouds {
    pub clouds: Vec<(SurfaceCloud, SurfaceCloud)>,
    /// Per frame: a cloud with its normals.
    pub ms_per_frame: f64,
}

/// Everything [`PreparedPairs::measure`] timed, in ms, and whether the searches agree.
#[derive(Debug, Clone)]
pub struct OverlapTimes {
    /// Mean points per full-resolution frame.
    pub mean_points: f64,
    pub brute: f64,
    pub tree: f64,
    pub grid: f64,
    /// Index builds per pair of sampled clouds (both frames).
    pub tree_build: f64,
    pub grid_build: f64,
    pub full_grid: f64,
    pub full_tree: f64,
    pub full_pixel: f64,
    pub sampled_tree: f64,
    pub sampled_pixel: f64,
    /// A full cloud with normals, per frame; with the 3×3 fit instead.
    pub cloud: f64,
    pub cloud_3x3: f64,
    /// Full-resolution index builds per pair (both frames) and both directions' queries.
    pub full_tree_build: f64,
    pub full_pixel_build: f64,
    pub full_tree_query: f64,
    pub full_pixel_query: f64,
    pub reprojection: f64,
    pub superglue: f64,
    /// MapAnything's covisibility at a long side of 224, the resize of both maps included.
    pub mapanything_224: f64,
    /// D2-Net's SfM covisibility of a synthetic 1,000-image model, all ordered pairs.
    pub sfm: f64,
    pub sfm_observations: usize,
    pub agree_tree_brute: bool,
    pub agree_grid_brute: bool,
    pub agree_pixel_tree: bool,
    pub agree_pixel_grid: bool,
    pub agree_sampled_pixel_tree: bool,
    /// Both directions' hits of each full-resolution pair by the pixel index.
    pub full_hits: Vec<[u64; 2]>,
}

impl PreparedPairs {
    /// `pairs` pairs of `scene`'s frames spread over it (k·step and k·step + 7), their depth
    /// maps and clouds of `points` sampled points.
    pub fn read(scene: &Scene, pairs: usize, brute_pairs: usize, points: usize) -> Result<Self> {
        let n = scene.frames.len();
        let step = (n / pairs.max(1)).max(1);
        let pairs: Vec<(usize, usize)> =
            (0..pairs).map(|k| ((k * step) % n, (k * step + 7) % n)).filter(|(a, b)| a != b).collect();
        let load = |i: usize| -> Result<DepthFrame> {
            let f = &scene.frames[i];
            Ok((f.load_depth()?, f.camera))
        };
        let depths: Vec<_> = pairs.iter().map(|&(a, b)| Ok((load(a)?, load(b)?))).collect::<Result<_>>()?;
        let mut prepared = PreparedPairs {
            pairs,
            depths,
            sampled: Vec::new(),
            points,
            brute_pairs,
            support: NormalSupport::default(),
            radius: Radius::METRIC_DEFAULT,
        };
        prepared.sampled = prepared
            .depths
            .iter()
            .enumerate()
            .map(|(k, (a, b))| {
                let s = |seed| PointSampling::Random { count: points, seed };
                Ok((prepared.cloud(a, s(2 * k as u64))?, prepared.cloud(b, s(2 * k as u64 + 1))?))
            })
            .collect::<Result<_>>()?;
        Ok(prepared)
    }

    fn cloud_with(
        &self,
        (depth, camera): &DepthFrame,
        sampling: PointSampling,
        normals: NormalSupport,
    ) -> Result<SurfaceCloud> {
        SurfaceCloud::from_depth(depth, camera, &CloudOptions { sampling, normals: Some(normals) })
            .map_err(|e| ScenesError::geometry("<bench cloud>", e))
    }

    fn cloud(&self, frame: &DepthFrame, sampling: PointSampling) -> Result<SurfaceCloud> {
        self.cloud_with(frame, sampling, self.support)
    }

    /// Every valid pixel's cloud (with normals) of both frames of each pair, timed; `tick`
    /// hears each pair.
    pub fn full(&self, tick: &dyn Fn()) -> Result<FullClouds> {
        let start = Instant::now();
        let clouds = self
            .depths
            .iter()
            .map(|(a, b)| {
                tick();
                Ok((self.cloud(a, PointSampling::All)?, self.cloud(b, PointSampling::All)?))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(FullClouds {
            ms_per_frame: 1e3 * start.elapsed().as_secs_f64() / (2 * clouds.len().max(1)) as f64,
            clouds,
        })
    }

    /// Times every search and measure on the pairs, with their [`PreparedPairs::full`] clouds.
    pub fn measure(&self, full: &FullClouds) -> Result<OverlapTimes> {
        let (cloud, full) = (full.ms_per_frame, &full.clouds[..]);
        let params = NsoParams::default();
        let radius = self.radius;
        let sampled = &self.sampled;
        // 1. Sampled clouds, indexes built once per frame (as the overlap job does).
        let (tree_build, trees) =
            time_per(sampled, |(a, b)| (KdTree::build(&a.points), KdTree::build(&b.points)));
        let (tree, tree_res) =
            time_per(&sampled.iter().zip(&trees).collect::<Vec<_>>(), |((a, b), (ta, tb))| {
                pair_overlap(a, ta, b, tb, &params)
            });
        let (grid_build, grids) = time_per(sampled, |(a, b)| {
            (VoxelGrid::build(&a.points, radius), VoxelGrid::build(&b.points, radius))
        });
        let (grid, grid_res) =
            time_per(&sampled.iter().zip(&grids).collect::<Vec<_>>(), |((a, b), (ga, gb))| {
                pair_overlap(a, ga, b, gb, &params)
            });
        let brute_set = &sampled[..self.brute_pairs.min(sampled.len()).max(1)];
        // The released generator's method: every distance of the |x|×|y| matrix, nearest per row.
        let (brute, brute_res) = time_per(brute_set, |(a, b)| {
            pair_overlap(a, &BruteForce { points: &a.points }, b, &BruteForce { points: &b.points }, &params)
        });
        let agree = |x: &[geometry::Result<PairOverlap>], y: &[geometry::Result<PairOverlap>]| {
            x.iter().zip(y).all(|(p, q)| match (p, q) {
                (Ok(p), Ok(q)) => p.forward.hits == q.forward.hits && p.backward.hits == q.backward.hits,
                _ => false,
            })
        };

        // 2. Every valid pixel: clouds (with normals) built per frame, then per pair both
        //    indexes built and both directions queried — what SciPy's cKDTree was timed on.
        let start = Instant::now();
        for (a, b) in &self.depths {
            for frame in [a, b] {
                self.cloud_with(frame, PointSampling::All, NormalSupport::Pixels3x3)?;
            }
        }
        let cloud_3x3 = 1e3 * start.elapsed().as_secs_f64() / (2 * self.depths.len().max(1)) as f64;
        let cams: Vec<(Camera, Camera)> = self.depths.iter().map(|(a, b)| (a.1, b.1)).collect();
        let pixel_index = |cloud: &SurfaceCloud, camera| {
            PixelIndex::build(cloud, camera).ok_or_else(|| {
                ScenesError::invalid("<bench cloud>", "a depth map's cloud has no pixel index")
            })
        };
        let with_cams: Vec<_> = full.iter().zip(&cams).collect();
        let (full_tree, full_tree_res) = time_per(full, |(a, b)| {
            let (ta, tb) = rayon::join(|| KdTree::build(&a.points), || KdTree::build(&b.points));
            pair_overlap(a, &ta, b, &tb, &params)
        });
        let (full_pixel, full_pixel_res) = time_per(&with_cams, |((a, b), (ca, cb))| {
            let (ia, ib) = rayon::join(|| pixel_index(a, ca), || pixel_index(b, cb));
            Ok::<_, ScenesError>(pair_overlap(a, &ia?, b, &ib?, &params))
        });
        let full_pixel_res: Vec<geometry::Result<PairOverlap>> =
            full_pixel_res.into_iter().collect::<Result<_>>()?;
        let (full_grid, full_grid_res) = time_per(full, |(a, b)| {
            let (ga, gb) =
                rayon::join(|| VoxelGrid::build(&a.points, radius), || VoxelGrid::build(&b.points, radius));
            pair_overlap(a, &ga, b, &gb, &params)
        });
        // Builds and queries on their own, and the `--target-points all` case: sampled points
        // of each frame searched among every pixel of the other.
        let (full_tree_build, full_trees) =
            time_per(full, |(a, b)| (KdTree::build(&a.points), KdTree::build(&b.points)));
        let (full_pixel_build, full_pixels) = time_per(&with_cams, |((a, b), (ca, cb))| {
            Ok::<_, ScenesError>((pixel_index(a, ca)?, pixel_index(b, cb)?))
        });
        let full_pixels: Vec<(PixelIndex, PixelIndex)> = full_pixels.into_iter().collect::<Result<_>>()?;
        let (full_tree_query, _) =
            time_per(&full.iter().zip(&full_trees).collect::<Vec<_>>(), |((a, b), (ta, tb))| {
                pair_overlap(a, ta, b, tb, &params)
            });
        let (full_pixel_query, _) =
            time_per(&full.iter().zip(&full_pixels).collect::<Vec<_>>(), |((a, b), (ia, ib))| {
                pair_overlap(a, ia, b, ib, &params)
            });
        let indices: Vec<usize> = (0..full.len()).collect();
        let (sampled_tree, sampled_tree_res) = time_per(&indices, |&k| {
            let ((sa, sb), (fa, fb), (ta, tb)) = (&sampled[k], &full[k], &full_trees[k]);
            Ok::<_, geometry::GeometryError>((
                directed_overlap(sa, fb, tb, &params)?,
                directed_overlap(sb, fa, ta, &params)?,
            ))
        });
        let (sampled_pixel, sampled_pixel_res) = time_per(&indices, |&k| {
            let ((sa, sb), (fa, fb), (ia, ib)) = (&sampled[k], &full[k], &full_pixels[k]);
            Ok::<_, geometry::GeometryError>((
                directed_overlap(sa, fb, ib, &params)?,
                directed_overlap(sb, fa, ia, &params)?,
            ))
        });
        // The measures on request (`overlap --measure`), both directions of each pair, from the
        // depth maps alone (resized first, for the measures that resize, inside the timing).
        let covisibility = |measure: Measure| -> Result<f64> {
            let options = measure
                .reprojection()
                .ok_or_else(|| ScenesError::invalid("<bench>", "not a reprojection measure"))?;
            let (ms, results) = time_per(&self.depths, |((da, ca), (db, cb))| {
                let small = match measure.resize() {
                    Some(side) => Some((
                        geometry::resize_like_mapanything(da, ca, side)?,
                        geometry::resize_like_mapanything(db, cb, side)?,
                    )),
                    None => None,
                };
                let ((da, ca), (db, cb)) = match &small {
                    Some(((da, ca), (db, cb))) => ((da, ca), (db, cb)),
                    None => ((da, ca), (db, cb)),
                };
                let a = geometry::reprojection_covisibility(da, ca, db, cb, &options);
                a.and(geometry::reprojection_covisibility(db, cb, da, ca, &options))
            });
            results
                .into_iter()
                .find_map(std::result::Result::err)
                .map_or(Ok(ms), |e| Err(ScenesError::geometry(format!("<bench {measure}>"), e)))
        };
        let reprojection = covisibility(Measure::Reprojection)?;
        let superglue = covisibility(Measure::Superglue)?;
        let mapanything_224 = covisibility(Measure::Mapanything224)?;
        // D2-Net's SfM covisibility needs no depth: a synthetic model of the size of a
        // MegaDepth scene's (1,000 images, 300,000 points).
        let model = geometry::synthetic_model(1000, 300_000);
        let sfm_observations = model.iter().map(|i| i.points.len()).sum();
        let (sfm, sfm_results) =
            time_per(&[()], |_| geometry::sfm_covisibility(&model, &geometry::SfmOptions::default()));
        if let Some(Err(e)) = sfm_results.into_iter().next() {
            return Err(ScenesError::geometry("<bench sfm>", e));
        }
        let mean_points =
            full.iter().map(|(a, b)| (a.len() + b.len()) as f64 / 2.0).sum::<f64>() / full.len() as f64;
        Ok(OverlapTimes {
            mean_points,
            brute,
            tree,
            grid,
            tree_build,
            grid_build,
            full_grid,
            full_tree,
            full_pixel,
            sampled_tree,
            sampled_pixel,
            cloud,
            cloud_3x3,
            full_tree_build,
            full_pixel_build,
            full_tree_query,
            full_pixel_query,
            reprojection,
            superglue,
            mapanything_224,
            sfm,
            sfm_observations,
            agree_tree_brute: agree(&tree_res[..brute_res.len()], &brute_res),
            agree_grid_brute: agree(&grid_res[..brute_res.len()], &brute_res),
            agree_pixel_tree: agree(&full_pixel_res, &full_tree_res),
            agree_pixel_grid: agree(&full_pixel_res, &full_grid_res),
            agree_sampled_pixel_tree: sampled_pixel_res
                .iter()
                .zip(&sampled_tree_res)
                .all(|(a, b)| matches!((a, b), (Ok(a), Ok(b)) if a == b)),
            full_hits: full_pixel_res
                .iter()
                .filter_map(|r| r.as_ref().ok())
                .map(|o| [u64::from(o.forward.hits), u64::from(o.backward.hits)])
                .collect(),
        })
    }
}

/// The SciPy reference of the full-resolution rows, run by a Python with SciPy.
const SCIPY_OVERLAP: &str = include_str!("../benchmarks/bench_overlap.py");

/// SciPy's timing of the same pairs: mean ms per pair and, per pair, its hits both ways.
#[derive(Debug, Clone)]
pub struct SciPyRun {
    pub ms: f64,
    pub hits: Vec<[u64; 2]>,
}

/// NSO of each pair of `pairs` by SciPy's cKDTree (both trees built per pair, `workers`
/// threads), run by `python`: the baseline of the full-resolution rows.
pub fn scipy_baseline(
    pairs: &[(SurfaceCloud, SurfaceCloud)],
    radius: f32,
    workers: usize,
    python: &std::path::Path,
) -> Result<SciPyRun> {
    let dir = tempfile::tempdir().map_err(|e| ScenesError::io("a temporary folder", e))?;
    let write = |name: String, values: &[geometry::Point3]| {
        let bytes: Vec<u8> = values.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).map_err(|e| ScenesError::io(path, e))
    };
    for (k, (a, b)) in pairs.iter().enumerate() {
        for (side, cloud) in [("a", a), ("b", b)] {
            write(format!("{k}-{side}-points.f32"), &cloud.points)?;
            write(format!("{k}-{side}-normals.f32"), &cloud.normals)?;
        }
    }
    let script = dir.path().join("bench_overlap.py");
    std::fs::write(&script, SCIPY_OVERLAP).map_err(|e| ScenesError::io(&script, e))?;
    let out = std::process::Command::new(python)
        .arg(&script)
        .arg(dir.path())
        .args([pairs.len().to_string(), radius.to_string(), workers.to_string()])
        .output()
        .map_err(|e| ScenesError::io(python, e))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<(f64, [u64; 2])> = text
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.strip_prefix("pair ")?.split_whitespace().collect();
            Some((f.get(1)?.parse().ok()?, [f.get(2)?.parse().ok()?, f.get(3)?.parse().ok()?]))
        })
        .collect();
    if !out.status.success() || rows.len() != pairs.len() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("no output");
        return Err(ScenesError::invalid(python, format!("failed: {last}")));
    }
    Ok(SciPyRun {
        ms: rows.iter().map(|r| r.0).sum::<f64>() / rows.len() as f64,
        hits: rows.into_iter().map(|r| r.1).collect(),
    })
}
