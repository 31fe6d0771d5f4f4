//! What a hostile new user meets: one row per bad input, with the exit code, the words the
//! message must (and must not) contain, and the outputs that must not exist afterwards.
//!
//! Every row runs on its own copy of a small fixture (a synthetic scene, its ground truth, a
//! one-step model and its gallery), which the row's `setup` may break first. Every row also
//! checks what holds for all of them: no panic, an OS error said once, and no temporary file
//! left anywhere under the row's folder.

mod common;

use std::path::{Path, PathBuf};

use common::{boxoverlap, copy_tree, fixture, ok, s, stderr, SMALL_MODEL};

/// The folders a row works in (all inside its own temporary folder).
struct Ctx {
    root: PathBuf,
    scene: PathBuf,
    gt: PathBuf,
    model: PathBuf,
    gallery: PathBuf,
    /// Where the row's command writes (absent before it runs).
    out: PathBuf,
}

impl Ctx {
    fn p(&self, path: &Path) -> String {
        s(path).to_owned()
    }

    /// The scene's frame file `frame-NNNNNN.<what>`.
    fn frame(&self, i: usize, what: &str) -> PathBuf {
        self.scene.join(format!("data/frame-{i:06}.{what}"))
    }

    fn overlap(&self, extra: &[&str]) -> Vec<String> {
        let mut v = vec!["overlap".to_owned(), self.p(&self.scene), "--out".into(), self.p(&self.out)];
        v.extend(extra.iter().map(|x| (*x).to_owned()));
        v
    }

    fn train(&self, extra: &[&str]) -> Vec<String> {
        let mut v: Vec<String> = ["train", s(&self.scene), "--train-gt", s(&self.gt), "--out", s(&self.out)]
            .map(String::from)
            .into();
        v.extend(SMALL_MODEL.iter().chain(extra).map(|x| (*x).to_owned()));
        v
    }

    fn query(&self, extra: &[&str]) -> Vec<String> {
        let image = self.frame(3, "color.png");
        let mut v: Vec<String> =
            ["query", s(&image), "--model", s(&self.model), "--gallery", s(&self.gallery)]
                .map(String::from)
                .into();
        v.extend(extra.iter().map(|x| (*x).to_owned()));
        v
    }
}

struct Case {
    name: &'static str,
    /// Breaks the row's copy of the fixture.
    setup: fn(&Ctx),
    args: fn(&Ctx) -> Vec<String>,
    /// 2 for usage errors (clap's code), 1 for everything else.
    code: i32,
    says: &'static [&'static str],
    never_says: &'static [&'static str],
    /// Paths under `out` that must not exist afterwards.
    absent: &'static [&'static str],
}

fn intact(_: &Ctx) {}

const GT_OUTPUTS: &[&str] = &["overlap.json", "pairs.csv", "pairs.txt", "nso.npy", "nso.png"];
const CHECKPOINTS: &[&str] = &["last", "best", "curves.csv"];

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "missing scene",
            setup: intact,
            args: |c| {
                let mut v = c.overlap(&[]);
                v[1] = c.p(&c.root.join("no-such-scene"));
                v
            },
            code: 1,
            says: &["no-such-scene", "no such file"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "corrupt depth PNG",
            setup: |c| std::fs::write(c.frame(3, "depth.png"), b"\x89PNG\r\n\x1a\n not really").unwrap(),
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["frame-000003.depth.png"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "NaN in a pose",
            setup: |c| {
                let path = c.frame(2, "pose.txt");
                let text = std::fs::read_to_string(&path).unwrap();
                let mut lines: Vec<&str> = text.lines().collect();
                lines[1] = "0 nan 0 0";
                std::fs::write(path, lines.join("\n")).unwrap();
            },
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["frame-000002.pose.txt:2"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "depth map of the wrong size",
            setup: |c| {
                let small = geometry::DepthMap::new(32, 24, vec![1.0; 32 * 24]).unwrap();
                scenes::write_png16(&c.frame(4, "depth.png"), &small, 0.001).unwrap();
            },
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["frame-000004.depth.png", "32"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "intrinsics written for another resolution",
            setup: |c| {
                let k = "5.85e+02 0 3.195e+02\n0 5.85e+02 2.395e+02\n0 0 1\n";
                std::fs::write(c.scene.join("data/camera-intrinsics.txt"), k).unwrap();
            },
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["camera-intrinsics.txt", "principal point"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "TUM lists of different recordings",
            setup: |c| {
                let tum = c.root.join("tum");
                std::fs::create_dir_all(&tum).unwrap();
                std::fs::write(tum.join("rgb.txt"), "# rgb\n1.0 rgb/1.png\n").unwrap();
                std::fs::write(tum.join("depth.txt"), "# depth\n50.0 depth/1.png\n").unwrap();
                std::fs::write(tum.join("groundtruth.txt"), "# truth\n90.0 0 0 0 0 0 0 1\n").unwrap();
            },
            args: |c| {
                let mut v = c.overlap(&[]);
                v[1] = c.p(&c.root.join("tum"));
                v
            },
            code: 1,
            says: &["depth.txt", "none of its 1 depth frames", "one recording"],
            never_says: &["the scene has no frames"],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "malformed COLMAP cameras.txt",
            setup: |c| {
                let ws = c.root.join("colmap");
                std::fs::create_dir_all(ws.join("sparse")).unwrap();
                std::fs::create_dir_all(ws.join("stereo/depth_maps")).unwrap();
                std::fs::write(ws.join("sparse/cameras.txt"), "# cameras\n1 PINHOLE 640 480 500 500\n")
                    .unwrap();
                std::fs::write(ws.join("sparse/images.txt"), "").unwrap();
                std::fs::write(ws.join("sparse/points3D.txt"), "").unwrap();
            },
            args: |c| {
                let mut v = c.overlap(&["--format", "colmap"]);
                v[1] = c.p(&c.root.join("colmap"));
                v
            },
            code: 1,
            says: &["cameras.txt:2", "PINHOLE"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "negative radius",
            setup: intact,
            args: |c| c.overlap(&["--radius", "-1"]),
            code: 2,
            says: &["--radius", "-1 is not a radius", "(0, 1e6]"],
            never_says: &["-- -1"],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "zero frustum far plane",
            setup: intact,
            args: |c| c.overlap(&["--frustum-far", "0"]),
            code: 2,
            says: &["--frustum-far", "0 is not a length in (0, 1e6]"],
            never_says: &["depth.png"],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "memory in words",
            setup: intact,
            args: |c| c.overlap(&["--memory", "lots"]),
            code: 2,
            says: &["--memory", "2G"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "shard beyond the count",
            setup: intact,
            args: |c| c.overlap(&["--shard", "3/3"]),
            code: 2,
            says: &["--shard"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "output folder is a file",
            setup: |c| std::fs::write(&c.out, b"a file").unwrap(),
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["out"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "missing ground truth for training",
            setup: |c| std::fs::remove_dir_all(&c.gt).unwrap(),
            args: |c| c.train(&["--steps", "1"]),
            code: 1,
            says: &["gt", "no such file"],
            never_says: &[],
            absent: CHECKPOINTS,
        },
        Case {
            name: "train batch 0",
            setup: intact,
            args: |c| [c.train(&[]), vec!["--batch".into(), "0".into()]].concat(),
            code: 2,
            says: &["--batch"],
            never_says: &[],
            absent: CHECKPOINTS,
        },
        Case {
            name: "train batch 1",
            setup: intact,
            args: |c| [c.train(&[]), vec!["--batch".into(), "1".into()]].concat(),
            code: 2,
            says: &["--batch"],
            never_says: &[],
            absent: CHECKPOINTS,
        },
        Case {
            name: "train threads 0",
            setup: intact,
            args: |c| c.train(&["--threads", "0"]),
            code: 2,
            says: &["--threads"],
            never_says: &[],
            absent: CHECKPOINTS,
        },
        Case {
            name: "train threads -1",
            setup: intact,
            args: |c| c.train(&["--threads=-1"]),
            code: 2,
            says: &["--threads"],
            never_says: &[],
            absent: CHECKPOINTS,
        },
        Case {
            name: "train zero steps",
            setup: intact,
            args: |c| c.train(&["--steps", "0"]),
            code: 2,
            says: &["--steps"],
            never_says: &[],
            absent: CHECKPOINTS,
        },
        Case {
            name: "train zero minutes",
            setup: intact,
            args: |c| c.train(&["--minutes", "0"]),
            code: 2,
            says: &["--minutes"],
            never_says: &[],
            absent: CHECKPOINTS,
        },
        Case {
            name: "resume with nothing to resume",
            setup: intact,
            args: |c| c.train(&["--steps", "1", "--resume"]),
            code: 1,
            says: &["resume", "out"],
            never_says: &[],
            absent: &["best"],
        },
        Case {
            name: "embed batch 0",
            setup: intact,
            args: |c| {
                ["embed", "--model", s(&c.model), "--scene", s(&c.scene), "--batch", "0", "--out", s(&c.out)]
                    .map(String::from)
                    .into()
            },
            code: 2,
            says: &["--batch"],
            never_says: &[],
            absent: &["gallery.json"],
        },
        Case {
            name: "missing model",
            setup: |c| std::fs::remove_dir_all(&c.model).unwrap(),
            args: |c| {
                ["embed", "--model", s(&c.model), "--scene", s(&c.scene), "--out", s(&c.out)]
                    .map(String::from)
                    .into()
            },
            code: 1,
            says: &["last/config.json", "not a checkpoint"],
            never_says: &[],
            absent: &["gallery.json"],
        },
        Case {
            name: "weights replaced under a checkpoint",
            setup: |c| {
                std::fs::copy(c.model.join("optimizer.safetensors"), c.model.join("model.safetensors"))
                    .unwrap();
            },
            args: |c| {
                ["embed", "--model", s(&c.model), "--scene", s(&c.scene), "--out", s(&c.out)]
                    .map(String::from)
                    .into()
            },
            code: 1,
            says: &["model.safetensors", "hash", "replaced"],
            never_says: &[],
            absent: &["gallery.json"],
        },
        Case {
            name: "corrupt weights with a matching hash",
            setup: |c| {
                std::fs::write(c.model.join("model.safetensors"), b"abc").unwrap();
                set_config(c, |config| {
                    config["weights_fnv1a64"] = format!("{:016x}", boxes::fnv1a64(b"abc")).into()
                });
            },
            args: |c| {
                ["embed", "--model", s(&c.model), "--scene", s(&c.scene), "--out", s(&c.out)]
                    .map(String::from)
                    .into()
            },
            code: 1,
            says: &["model.safetensors", "not a safetensors file"],
            never_says: &["HeaderTooSmall", "MetadataIncompleteBuffer", "IoError"],
            absent: &["gallery.json"],
        },
        Case {
            name: "box weights under a vector config",
            setup: |c| set_config(c, |config| config["net"]["head"] = serde_json::json!({"kind": "vector"})),
            args: |c| {
                ["embed", "--model", s(&c.model), "--scene", s(&c.scene), "--out", s(&c.out)]
                    .map(String::from)
                    .into()
            },
            code: 1,
            says: &["model.safetensors", "does not fit its config.json"],
            never_says: &[],
            absent: &["gallery.json"],
        },
        Case {
            name: "gallery header that is not JSON",
            setup: |c| std::fs::write(c.gallery.join("gallery.json"), "{ not json").unwrap(),
            args: |c| c.query(&[]),
            code: 1,
            says: &["gallery.json", "not a gallery header"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "gallery of another checkpoint",
            setup: |c| {
                let path = c.gallery.join("gallery.json");
                let mut header: serde_json::Value =
                    serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
                header["checkpoint"] = "0123456789abcdef".into();
                std::fs::write(path, serde_json::to_vec(&header).unwrap()).unwrap();
            },
            args: |c| c.query(&[]),
            code: 1,
            says: &["gallery.json", "0123456789abcdef", "embed it again"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "window of three numbers",
            setup: intact,
            args: |c| c.query(&["--window", "0.1,0.9,0.2"]),
            code: 2,
            says: &["--window", "four numbers", "got 3"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "localize an empty folder of queries",
            setup: |c| std::fs::create_dir_all(c.root.join("no-queries-here")).unwrap(),
            args: |c| {
                [
                    "localize",
                    s(&c.scene),
                    "--split-block",
                    "2",
                    "--query-images",
                    s(&c.root.join("no-queries-here")),
                    "--out",
                    s(&c.out),
                ]
                .map(String::from)
                .into()
            },
            code: 1,
            says: &["no-queries-here", "no query images"],
            never_says: &["split is empty"],
            absent: &["summary.csv", "queries.csv"],
        },
        Case {
            name: "query intrinsics not numbers",
            setup: intact,
            args: |c| {
                [
                    "localize",
                    s(&c.scene),
                    "--query-images",
                    s(&c.scene),
                    "--query-intrinsics",
                    "500,500,x,240",
                ]
                .map(String::from)
                .into()
            },
            code: 2,
            says: &["--query-intrinsics", "x is not a length in pixels"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "eval without its ground truth",
            setup: intact,
            args: |c| {
                ["eval", s(&c.scene), "--model", s(&c.model), "--gt", s(&c.root.join("no-such-gt"))]
                    .map(String::from)
                    .into()
            },
            code: 1,
            says: &["no-such-gt"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "pairs from a missing gallery",
            setup: intact,
            args: |c| {
                [
                    "pairs",
                    "--gallery",
                    s(&c.root.join("no-such-gallery")),
                    "--out",
                    s(&c.out.join("pairs.txt")),
                ]
                .map(String::from)
                .into()
            },
            code: 1,
            says: &["no-such-gallery"],
            never_says: &[],
            absent: &["pairs.txt"],
        },
        // Hardening, second round: one row per class.
        Case {
            name: "pairs written over the gallery they read",
            setup: intact,
            args: |c| {
                ["pairs", "--gallery", s(&c.gallery), "--out", s(&c.gallery.join("gallery.json"))]
                    .map(String::from)
                    .into()
            },
            code: 2,
            says: &["--out", "--gallery", "written inside"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "eval's JSON written over the checkpoint's config",
            setup: intact,
            args: |c| {
                let json = c.model.join("config.json");
                ["eval", s(&c.scene), "--model", s(&c.model), "--gt", s(&c.gt), "--json", s(&json)]
                    .map(String::from)
                    .into()
            },
            code: 2,
            says: &["--json", "--model", "config.json"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "pairs written over the ground truth's pair list, through a symlink",
            setup: |c| std::os::unix::fs::symlink(&c.gt, c.root.join("gt-link")).unwrap(),
            args: |c| {
                let out = c.root.join("gt-link/pairs.txt");
                ["pairs", "--gallery", s(&c.gallery), "--recall-gt", s(&c.gt), "--out", s(&out)]
                    .map(String::from)
                    .into()
            },
            code: 2,
            says: &["--out", "--recall-gt"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "overlap into the scene folder itself",
            setup: intact,
            args: |c| {
                let mut v = c.overlap(&[]);
                v[3] = c.p(&c.scene);
                v
            },
            code: 2,
            says: &["--out", "the scene"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "a pose that never ends",
            setup: |c| replace_with_link(&c.frame(2, "pose.txt"), Path::new("/dev/zero")),
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["frame-000002.pose.txt", "larger than"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "intrinsics that never end",
            setup: |c| replace_with_link(&c.scene.join("data/camera-intrinsics.txt"), Path::new("/dev/zero")),
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["camera-intrinsics.txt", "larger than"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a gallery header that never ends",
            setup: |c| replace_with_link(&c.gallery.join("gallery.json"), Path::new("/dev/zero")),
            args: |c| c.query(&[]),
            code: 1,
            says: &["gallery.json", "larger than"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "a radius beyond f32 is quoted as given",
            setup: intact,
            args: |c| c.overlap(&["--radius", "1e308"]),
            code: 2,
            says: &["--radius", "1e308", "(0, 1e6]"],
            never_says: &["got inf", "inf is not"],
            absent: &[""],
        },
        Case {
            name: "a radius whose footprint cell overflows",
            setup: intact,
            args: |c| c.overlap(&["--radius", "1e38"]),
            code: 2,
            says: &["--radius", "1e38"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "2^64 - 1 partners per image",
            setup: intact,
            args: |c| c.overlap(&["--pairs", "18446744073709551615"]),
            code: 2,
            says: &["--pairs", "18446744073709551615"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a split block of 0",
            setup: intact,
            args: |c| c.overlap(&["--split", "train", "--split-block", "0"]),
            code: 2,
            says: &["--split-block"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a crop grid finer than the frames",
            setup: intact,
            args: |c| c.overlap(&["--crop-grid", "1000x1000"]),
            code: 2,
            says: &["--crop-grid", "64×48"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a synthetic image of 10^10 pixels",
            setup: intact,
            args: |c| {
                ["synth", "--out", s(&c.out), "--width", "100000", "--height", "100000"]
                    .map(String::from)
                    .into()
            },
            code: 2,
            says: &["--width", "100000"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a synthetic image too large as a whole",
            setup: intact,
            args: |c| {
                ["synth", "--out", s(&c.out), "--width", "8192", "--height", "8192"].map(String::from).into()
            },
            code: 2,
            says: &["--width 8192 --height 8192", "samples per frame"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a benchmark of 0 steps",
            setup: intact,
            args: |_| ["bench", "train", "--steps", "0"].map(String::from).into(),
            code: 2,
            says: &["--steps"],
            never_says: &["Traceback"],
            absent: &[],
        },
        Case {
            name: "localize on 0 threads",
            setup: intact,
            args: |c| {
                ["localize", s(&c.scene), "--threads", "0", "--out", s(&c.out)].map(String::from).into()
            },
            code: 2,
            says: &["--threads", "[1, 1024]"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a negative pose angle",
            setup: intact,
            args: |c| {
                ["localize", s(&c.scene), "--max-angle", "-5", "--out", s(&c.out)].map(String::from).into()
            },
            code: 2,
            says: &["--max-angle", "[0, 180]"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a flip probability of 2",
            setup: intact,
            args: |c| c.train(&["--flip", "2"]),
            code: 2,
            says: &["--flip", "[0, 1]"],
            never_says: &[],
            absent: &[""],
        },
        // D2-Net's scale ratio (≥ 1) is an output of `overlap`, not an overlap to learn,
        // score or rank by: refused before any ground truth is read.
        Case {
            name: "training on the scale ratio",
            setup: intact,
            args: |c| c.train(&["--target", "sfm-scale"]),
            code: 2,
            says: &["--target", "sfm-scale", "scale ratio", "not an overlap in [0, 1]"],
            never_says: &["no sfm-scale", "possible values"],
            absent: &[""],
        },
        Case {
            name: "scoring against the scale ratio",
            setup: intact,
            args: |c| {
                ["eval", s(&c.scene), "--model", s(&c.model), "--gt", s(&c.gt), "--target", "sfm-scale"]
                    .map(String::from)
                    .into()
            },
            code: 2,
            says: &["--target", "sfm-scale", "scale ratio", "not an overlap in [0, 1]"],
            never_says: &["no sfm-scale"],
            absent: &[],
        },
        Case {
            name: "an oracle ranking by the scale ratio",
            setup: intact,
            args: |c| {
                [
                    "localize",
                    s(&c.scene),
                    "--nso-gt",
                    s(&c.gt),
                    "--oracle-measure",
                    "sfm-scale",
                    "--out",
                    s(&c.out),
                ]
                .map(String::from)
                .into()
            },
            code: 2,
            says: &["--oracle-measure", "sfm-scale", "scale ratio", "not an overlap in [0, 1]"],
            never_says: &["no sfm-scale"],
            absent: &[""],
        },
        Case {
            name: "training on the shared-point count",
            setup: intact,
            args: |c| c.train(&["--target", "sfm-count"]),
            code: 2,
            says: &["--target", "sfm-count", "count of shared points", "not an overlap in [0, 1]"],
            never_says: &["no sfm-count", "possible values"],
            absent: &[""],
        },
        Case {
            name: "a scale overlap of 2",
            setup: intact,
            args: |c| {
                ["eval", s(&c.scene), "--model", s(&c.model), "--gt", s(&c.gt), "--scale-min-overlap", "2"]
                    .map(String::from)
                    .into()
            },
            code: 2,
            says: &["--scale-min-overlap", "[0, 1]"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "a group larger than the batch",
            setup: intact,
            args: |c| {
                let mut v = c.train(&[]);
                let group = v.iter().position(|a| a == "--group").unwrap();
                v[group + 1] = "7".into();
                v
            },
            code: 2,
            says: &["--group 7", "--batch 6"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a sparse sample (a usage error after parsing exits 2)",
            setup: intact,
            args: |c| c.overlap(&["--outputs", "sparse", "--pairs", "2"]),
            code: 2,
            says: &["--outputs sparse"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "a frame without its colour image",
            setup: |c| std::fs::remove_file(c.frame(2, "color.png")).unwrap(),
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["frame-000002.depth.png", "without a colour image"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "training on ground truth of another scene",
            setup: |c| common::synth_seed(&c.root.join("other"), 6, [64, 48], 1),
            args: |c| {
                let mut v = c.train(&[]);
                v[1] = c.p(&c.root.join("other"));
                v
            },
            code: 1,
            says: &["another scene", "fingerprint"],
            never_says: &[],
            absent: &["last", "cache"],
        },
        Case {
            name: "evaluating on ground truth of another scene",
            setup: |c| common::synth_seed(&c.root.join("other"), 6, [64, 48], 1),
            args: |c| {
                ["eval", s(&c.root.join("other")), "--model", s(&c.model), "--gt", s(&c.gt)]
                    .map(String::from)
                    .into()
            },
            code: 1,
            says: &["another scene", "fingerprint"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "localizing with the NSO of another scene",
            setup: |c| common::synth_seed(&c.root.join("other"), 6, [64, 48], 1),
            args: |c| {
                let other = c.root.join("other");
                ["localize", s(&other), "--split-block", "1", "--nso-gt", s(&c.gt), "--out", s(&c.out)]
                    .map(String::from)
                    .into()
            },
            code: 1,
            says: &["another scene", "fingerprint"],
            never_says: &[],
            absent: &[""],
        },
        Case {
            name: "recall of a scene's gallery against another scene's ground truth",
            setup: |c| {
                let other = c.root.join("other");
                common::synth_seed(&other, 6, [64, 48], 1);
                let gt = c.root.join("other-gt");
                ok(&boxoverlap(&["overlap", s(&other), "--points", "100", "--out", s(&gt)]));
            },
            args: |c| {
                let gt = c.root.join("other-gt");
                [
                    "pairs",
                    "--gallery",
                    s(&c.gallery),
                    "--recall-gt",
                    s(&gt),
                    "--out",
                    s(&c.out.join("pairs.txt")),
                ]
                .map(String::from)
                .into()
            },
            code: 1,
            says: &["another scene", "the gallery's scene"],
            never_says: &[],
            absent: &["pairs.txt"],
        },
        Case {
            name: "synth over another scene",
            setup: intact,
            args: |c| {
                ["synth", "--out", s(&c.scene), "--frames", "4", "--seed", "9"].map(String::from).into()
            },
            code: 1,
            says: &["already holds another scene"],
            never_says: &[],
            absent: &[],
        },
        Case {
            name: "an output folder another process holds",
            setup: |c| {
                std::fs::create_dir_all(&c.out).unwrap();
                let held = atomic::OutputFolder::lock(&c.out).unwrap();
                // Held for the rest of the test process; the row's folder is its own.
                std::mem::forget(held);
            },
            args: |c| c.overlap(&[]),
            code: 1,
            says: &["another boxoverlap process is writing"],
            never_says: &[],
            absent: GT_OUTPUTS,
        },
        Case {
            name: "a pickled weights file is not unpickled",
            setup: |c| {
                // A pickle whose loading runs `open(PAYLOAD, 'w')`: it must never be loaded.
                let payload = c.root.join("pwned");
                let pickle = format!("cbuiltins\nopen\n(V{}\nVw\ntR.", payload.display());
                std::fs::write(c.root.join("evil.pth"), pickle).unwrap();
            },
            args: |c| c.train(&["--weights", &c.p(&c.root.join("evil.pth"))]),
            code: 1,
            says: &["evil.pth", "--trust-pickle"],
            never_says: &[],
            absent: &["last"],
        },
    ]
}

/// Replaces `path` with a symlink to `target`.
fn replace_with_link(path: &Path, target: &Path) {
    std::fs::remove_file(path).unwrap();
    std::os::unix::fs::symlink(target, path).unwrap();
}

fn set_config(c: &Ctx, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = c.model.join("config.json");
    let mut config: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut config);
    std::fs::write(path, serde_json::to_vec_pretty(&config).unwrap()).unwrap();
}

/// Temporary files of atomic writes (`.boxoverlap-*.tmp`, and galleries' and checkpoints'
/// `.NAME.tmp`) anywhere under `dir`.
fn temporary_files(dir: &Path, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.ends_with(".tmp") {
            found.push(entry.path());
        }
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            temporary_files(&entry.path(), found);
        }
    }
}

#[test]
fn every_bad_input_gets_a_clear_error_and_leaves_nothing_behind() {
    let pristine = fixture();
    let mut failures = Vec::new();
    for case in cases() {
        let tmp = tempfile::tempdir().unwrap();
        copy_tree(pristine, tmp.path());
        let root = tmp.path().to_path_buf();
        let ctx = Ctx {
            scene: root.join("scene"),
            gt: root.join("gt"),
            model: root.join("run/last"),
            gallery: root.join("gallery"),
            out: root.join("out"),
            root,
        };
        (case.setup)(&ctx);
        let args = (case.args)(&ctx);
        let run = boxoverlap(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let err = stderr(&run);
        let mut wrong = Vec::new();
        if run.status.code() != Some(case.code) {
            wrong.push(format!("exit code {:?}, not {}", run.status.code(), case.code));
        }
        let lower = err.to_lowercase();
        for word in case.says {
            if !lower.contains(&word.to_lowercase()) {
                wrong.push(format!("does not say {word:?}"));
            }
        }
        for word in case.never_says.iter().chain(&["panicked", "RUST_BACKTRACE", "Os {"]) {
            if err.contains(word) {
                wrong.push(format!("says {word:?}"));
            }
        }
        if err.matches("(os error").count() > 1 {
            wrong.push("says the OS error twice".into());
        }
        for path in case.absent {
            if ctx.out.join(path).exists() {
                wrong.push(format!("left {path}"));
            }
        }
        if ctx.root.join("pwned").exists() {
            wrong.push("ran code from a weights file".into());
        }
        let mut stray = Vec::new();
        temporary_files(&ctx.root, &mut stray);
        if !stray.is_empty() {
            wrong.push(format!("left temporary files {stray:?}"));
        }
        if !wrong.is_empty() {
            failures.push(format!(
                "{}: {}\n  {}\n  stderr: {err}",
                case.name,
                wrong.join("; "),
                args.join(" ")
            ));
        }
    }
    assert!(failures.is_empty(), "{} rows failed:\n{}", failures.len(), failures.join("\n"));
}
