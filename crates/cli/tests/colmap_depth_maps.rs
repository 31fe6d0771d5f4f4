//! `--depth-maps geometric|photometric` picks the COLMAP dense depth maps a subcommand reads.

mod common;

use std::path::Path;

use common::{boxoverlap, fails, ok, s};

const W: u32 = 32;
const H: u32 = 24;

/// A COLMAP depth map (`width&height&1&` then float32 row-major).
fn write_depth(path: &Path, value: impl Fn(u32, u32) -> f32) {
    let mut bytes = format!("{W}&{H}&1&").into_bytes();
    for y in 0..H {
        for x in 0..W {
            bytes.extend(value(x, y).to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap();
}

/// Two cameras 0.1 apart in x facing a wall at depth 2 (COLMAP text model, identity
/// rotations), with the depth maps of `kinds`: geometric valid only on the image's left half,
/// photometric valid everywhere.
fn workspace(dir: &Path, kinds: &[&str]) {
    let sparse = dir.join("sparse");
    let maps = dir.join("stereo/depth_maps");
    std::fs::create_dir_all(&sparse).unwrap();
    std::fs::create_dir_all(&maps).unwrap();
    std::fs::write(sparse.join("cameras.txt"), format!("1 PINHOLE {W} {H} 30 30 16 12\n")).unwrap();
    // world→camera t = −centre for identity rotations.
    std::fs::write(sparse.join("images.txt"), "1 1 0 0 0 0 0 0 1 a.png\n\n2 1 0 0 0 -0.1 0 0 1 b.png\n\n")
        .unwrap();
    std::fs::write(sparse.join("points3D.txt"), "").unwrap();
    for name in ["a.png", "b.png"] {
        for kind in kinds {
            let left_half = *kind == "geometric";
            write_depth(&maps.join(format!("{name}.{kind}.bin")), |x, _| {
                if left_half && x >= W / 2 {
                    0.0
                } else {
                    2.0
                }
            });
        }
    }
}

fn overlap(ws: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let args = [&["overlap", s(ws), "--format", "colmap", "--all-points", "--out", s(out)], extra].concat();
    boxoverlap(&args)
}

#[test]
fn depth_maps_option_selects_the_colmap_maps() {
    let tmp = tempfile::tempdir().unwrap();
    let both = tmp.path().join("both");
    workspace(&both, &["geometric", "photometric"]);
    let points = |extra: &[&str], out: &str| {
        let out = tmp.path().join(out);
        ok(&overlap(&both, &out, extra));
        let rows = scenes::pairs::read_pair_csv(&out.join("pairs.csv")).unwrap();
        assert_eq!(rows.len(), 1);
        (rows[0].points_a, rows[0].points_b)
    };
    // Every valid pixel is measured (--all-points): half of them in the geometric maps.
    let half = W * H / 2;
    assert_eq!(points(&[], "default"), (half, half));
    assert_eq!(points(&["--depth-maps", "geometric"], "geometric"), (half, half));
    assert_eq!(points(&["--depth-maps", "photometric"], "photometric"), (2 * half, 2 * half));

    // Without geometric maps the default names the missing file; photometric ones are read.
    let photometric_only = tmp.path().join("photometric-only");
    workspace(&photometric_only, &["photometric"]);
    let msg = fails(&overlap(&photometric_only, &tmp.path().join("x"), &[]));
    assert!(msg.contains("a.png.geometric.bin"), "{msg}");
    ok(&overlap(&photometric_only, &tmp.path().join("y"), &["--depth-maps", "photometric"]));
    let msg = fails(&boxoverlap(&["overlap", s(&both), "--depth-maps", "stereo"]));
    assert!(msg.contains("--depth-maps") && msg.contains("photometric"), "{msg}");
}
