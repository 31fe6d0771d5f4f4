"""`boxoverlap.torch` against the Rust CLI: checkpoints trained by `boxoverlap train`,
embedded by `boxoverlap embed`, loaded into the PyTorch module and embedded again.

Run: `bash scripts/setup-python.sh && .venv/bin/python -m pytest tests/python -q -k torch`
after `cargo build --release` (target/release/boxoverlap, or BOXOVERLAP_BIN). torch comes
into .venv with scripts/setup-libtorch.sh (the libtorch the CLI links is that wheel's).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np
import pytest

import boxoverlap as bo

import torch  # scripts/setup-libtorch.sh installs it into .venv

import boxoverlap.torch as bot

REPO = Path(__file__).resolve().parents[2]
BINARY = Path(os.environ.get("BOXOVERLAP_BIN", REPO / "target" / "release" / "boxoverlap")).absolute()
REDKITCHEN = (REPO / ".." / "shared" / "data" / "7scenes-redkitchen").resolve()
# The Rust and the Python network run the same libtorch kernels on the same pixels: the
# differences measured are 0; 1e-4 is the promise.
TOLERANCE = 1e-4
# A tiny network as crates/cli/tests/learning.rs trains it: the input differs from the
# 64×48 frames in both directions, so the resize is exercised.
SMALL = ["--batch", "6", "--group", "3", "--dim", "8"]


def run_cli(*args: str) -> str:
    result = subprocess.run([str(BINARY), *args], capture_output=True, text=True)
    assert result.returncode == 0, f"boxoverlap {' '.join(args)}:\n{result.stderr}"
    return result.stdout


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Tuple[Path, Path]:
    """A synthetic room (8 PNG frames of 64×48) and its ground truth."""
    root = tmp_path_factory.mktemp("torch")
    scene, gt = root / "scene", root / "gt"
    run_cli("synth", "--out", str(scene), "--frames", "8", "--width", "64", "--height", "48",
            "--supersampling", "1", "--seed", "3")
    run_cli("overlap", str(scene), "--points", "500", "--out", str(gt))
    return scene, gt


def train(scene: Tuple[Path, Path], name: str, *extra: str, steps: int = 2, size: str = "32x48") -> Path:
    """Trains a checkpoint with the CLI (batch norm's running statistics move, so eval mode
    is checked too) and returns its `best/` folder."""
    folder, gt = scene
    run = folder.parent / name
    if not (run / "best" / "config.json").exists():
        run_cli("train", str(folder), "--train-gt", str(gt), "--val-gt", str(gt), "--out", str(run),
                "--steps", str(steps), "--input", size, *SMALL, *extra)
    return run / "best"


def embed_cli(scene: Tuple[Path, Path], checkpoint: Path) -> Path:
    """The scene's frames embedded by `boxoverlap embed` into a gallery."""
    gallery = checkpoint.parent.parent / (checkpoint.parent.name + "-gallery")
    run_cli("embed", "--model", str(checkpoint), "--scene", str(scene[0]), "--out", str(gallery))
    return gallery


def frame_paths(scene: Tuple[Path, Path], names: List[str]) -> List[Path]:
    opened = bo.open_scene(scene[0])
    return [Path(opened[n].image) for n in names]


def gallery_vectors(gallery: Path) -> np.ndarray:
    """A vector gallery's N×D vectors read from its files with NumPy, independently of
    Gallery.arrays(): gallery.json names the safetensors file, whose header locates the
    `vectors` tensor."""
    meta = json.loads((gallery / "gallery.json").read_text())
    raw = (gallery / meta["tensors"]).read_bytes()
    n = int.from_bytes(raw[:8], "little")
    info = json.loads(raw[8 : 8 + n])["vectors"]
    assert info["dtype"] == "F32"
    start, end = info["data_offsets"]
    return np.frombuffer(raw[8 + n + start : 8 + n + end], dtype="<f4").reshape(info["shape"])


def check_boxes_match(scene: Tuple[Path, Path], checkpoint: Path) -> float:
    gallery = bo.Gallery.load(embed_cli(scene, checkpoint))
    lower, upper = gallery.arrays()
    assert upper is not None
    net = bot.load(checkpoint)
    assert net.checkpoint == gallery.checkpoint and not net.training
    got = net.embed(frame_paths(scene, gallery.names), batch_size=3)
    assert isinstance(got, bot.Boxes) and got.lower.shape == (len(gallery), gallery.dim)
    diff = max(float(np.abs(got.lower.numpy() - lower).max()), float(np.abs(got.upper.numpy() - upper).max()))
    assert diff <= TOLERANCE, f"{checkpoint}: max |Python − Rust| = {diff}"
    # Not a trivial network: the boxes differ between frames.
    assert np.abs(lower - lower[:1]).max() > 1e-3
    return diff


def test_small_box_checkpoint_gives_the_cli_embeddings(scene: Tuple[Path, Path]) -> None:
    check_boxes_match(scene, train(scene, "small-box", "--backbone", "small"))


def test_flip_average_checkpoint_gives_the_cli_embeddings(scene: Tuple[Path, Path]) -> None:
    """`average --flip-average` of one checkpoint: the same weights, the mean of each frame's
    and its mirror image's boxes, in Rust and here alike."""
    best = train(scene, "small-box", "--backbone", "small")
    flipped = best.parent.parent / "small-box-flip"
    if not (flipped / "config.json").exists():
        run_cli("average", str(best), "--flip-average", "--out", str(flipped))
    check_boxes_match(scene, flipped)
    net, plain = bot.load(flipped), bot.load(best)
    assert net.config.flip_average and net.checkpoint == plain.checkpoint + "+flip"
    images = net.load_images(frame_paths(scene, ["frame-000000", "frame-000001"]))
    with torch.no_grad():
        got, mirrored, one, other = net(images), net(images.flip(3)), plain(images), plain(images.flip(3))
    assert torch.allclose(got.lower, mirrored.lower, atol=1e-5), "an image and its mirror get one box"
    assert torch.allclose(got.upper, (one.upper + other.upper) / 2, atol=1e-6)


def test_vector_checkpoint_gives_the_cli_embeddings(scene: Tuple[Path, Path]) -> None:
    checkpoint = train(scene, "small-vector", "--backbone", "small", "--head", "vector")
    gallery = embed_cli(scene, checkpoint)
    names = json.loads((gallery / "gallery.json").read_text())["names"]
    expected = gallery_vectors(gallery)
    vectors, none = bo.Gallery.load(gallery).arrays()
    assert none is None and np.array_equal(vectors, expected)
    net = bot.load(checkpoint)
    assert net.fc2 is None and net.config.head == "vector" and net.config.volume is None
    got = net.embed(frame_paths(scene, names))
    assert isinstance(got, torch.Tensor) and got.shape == expected.shape
    diff = float(np.abs(got.numpy() - expected).max())
    assert diff <= TOLERANCE, f"max |Python − Rust| = {diff}"
    assert np.abs(expected - expected[:1]).max() > 1e-3


@pytest.mark.parametrize("backbone", ["resnet18", "resnet34", "resnet50", "efficientnet-lite0"])
def test_every_backbone_gives_the_cli_embeddings(scene: Tuple[Path, Path], backbone: str) -> None:
    extra = []
    if backbone == "efficientnet-lite0":
        # From its ImageNet weights (scripts/setup-libtorch.sh converts them): from scratch,
        # one step leaves batch norm near its initial statistics and 16 blocks deep every
        # frame gets nearly the same box, which would test little.
        extra = ["--weights", str(REPO / ".venv" / "weights" / "efficientnet-lite0.safetensors")]
    check_boxes_match(scene, train(scene, f"{backbone}-box", "--backbone", backbone, *extra, steps=1))


def test_gumbel_boxes_and_their_nbo(scene: Tuple[Path, Path]) -> None:
    checkpoint = train(scene, "small-gumbel", "--backbone", "small", "--box-kind", "gumbel")
    check_boxes_match(scene, checkpoint)
    volume = bot.load(checkpoint).config.volume
    assert volume is not None and volume.kind == "gumbel" and volume.beta > 0 and volume.tau > 0


def test_images_are_read_and_resized_as_rust_does(scene: Tuple[Path, Path]) -> None:
    """Pixel for pixel against the decoded, resized images `train` caches (`[N, 3, H, W]`
    u8, in the order of the ground truth's names)."""
    checkpoint = train(scene, "small-box", "--backbone", "small")
    names = (scene[1] / "nso.names.txt").read_text().split()
    (cache,) = (checkpoint.parent / "cache").glob("images-32x48-*.u8")
    rust = np.fromfile(cache, dtype=np.uint8).reshape(len(names), 3, 32, 48)
    python = np.stack([bot.read_image(p, (32, 48)) for p in frame_paths(scene, names)])
    np.testing.assert_array_equal(python, rust)
    # Enlarging too (48 → 40 rows, 64 → 80 columns).
    checkpoint = train(scene, "small-up", "--backbone", "small", steps=1, size="40x80")
    (cache,) = (checkpoint.parent / "cache").glob("images-40x80-*.u8")
    rust = np.fromfile(cache, dtype=np.uint8).reshape(len(names), 3, 40, 80)
    python = np.stack([bot.read_image(p, (40, 80)) for p in frame_paths(scene, names)])
    np.testing.assert_array_equal(python, rust)


def test_jpeg_files_agree_to_the_decoders_rounding(scene: Tuple[Path, Path], tmp_path: Path) -> None:
    """JPEG decoders differ (Pillow's libjpeg-turbo, Rust's zune-jpeg) by rounding: the
    embeddings agree to a few 1e-3 (measured: 1.4e-3 for this small CNN, 3.6e-3 for
    resnet18 at 32×48, 2.7e-3 at 128×160), not bit for bit. A channel swap or a wrong resize would be off by 0.1 or more."""
    checkpoint = train(scene, "small-box", "--backbone", "small")
    images = tmp_path / "jpg"
    images.mkdir()
    for i in (0, 200, 400):
        shutil.copy(REDKITCHEN / "data" / f"frame-{i:06d}.color.jpg", images)
    gallery = bo.Gallery.load(run_cli_embed_images(checkpoint, images, tmp_path / "gallery"))
    lower, upper = gallery.arrays()
    got = bot.load(checkpoint).embed([images / n for n in gallery.names])
    assert isinstance(got, bot.Boxes) and upper is not None
    diff = max(float(np.abs(got.lower.numpy() - lower).max()), float(np.abs(got.upper.numpy() - upper).max()))
    assert diff < 2e-2, f"max |Python − Rust| = {diff} on JPEG"


def run_cli_embed_images(checkpoint: Path, images: Path, out: Path) -> Path:
    run_cli("embed", "--model", str(checkpoint), "--images", str(images), "--out", str(out))
    return out


def test_nbo_and_losses_against_numpy(scene: Tuple[Path, Path]) -> None:
    rng = np.random.default_rng(1)
    centre = rng.normal(size=(5, 8))
    size = rng.uniform(0.2, 2.0, size=(5, 8))
    lower, upper = (centre - size / 2).astype(np.float32), (centre + size / 2).astype(np.float32)
    t = (torch.from_numpy(lower), torch.from_numpy(upper))
    cross = bot.cross_nbo(t, t).numpy()
    for i in range(5):
        for j in range(5):
            # The package's Rust NBO (boxes::algebra), smoothed with the training's ρ = 5.
            want = bo.nbo((lower[i], upper[i]), (lower[j], upper[j]), rho=5.0)
            assert abs(cross[i, j] - want) < 1e-5, (i, j, cross[i, j], want)
    aligned = bot.nbo((t[0][:3], t[1][:3]), (t[0][2:], t[1][2:]), 5.0).numpy()
    np.testing.assert_allclose(aligned, np.diag(cross[:3, 2:]), rtol=1e-6)
    # Losses: the masked means of train.rs, from NumPy.
    truth = rng.uniform(0, 1, size=(5, 5)).astype(np.float32)
    truth[0, 3] = truth[2, 1] = np.nan
    known = np.isfinite(truth) & ~np.eye(5, dtype=bool)
    want_box = np.mean((cross - np.nan_to_num(truth))[known] ** 2)
    assert abs(float(bot.box_loss(t, torch.from_numpy(truth))) - want_box) < 1e-6
    # The relative-scale term: log-ratio errors of the pairs with NSO ≥ 0.1 both ways,
    # from the NBO matrix itself (NBO(i→j)/NBO(j→i)), not from the volumes train.rs uses.
    truth[1, 4] = 0.05
    measured = known & (np.nan_to_num(truth) >= 0.1)
    both = measured & measured.T
    assert both.sum() >= 6 and not both[1, 4] and not both[4, 1]
    ratio = np.log(cross / cross.T) - np.log(np.where(both, truth, 1.0) / np.where(both, truth, 1.0).T)
    want_box = np.mean((cross - np.nan_to_num(truth))[known] ** 2)
    for weight in (0.5, 2.0):
        got = float(bot.box_loss(t, torch.from_numpy(truth), scale_weight=weight))
        assert abs(got - (want_box + weight * np.mean(np.abs(ratio[both])))) < 1e-5, weight
    # A geometric target: |ln NBO(i→j)/NBO(j→i) + 2 ln s(i→j)| where s is known.
    log_s = rng.normal(scale=0.3, size=(5, 5)).astype(np.float32)
    i, j = np.argwhere(both)[0]
    log_s[i, j] = np.nan  # a measured pair without a scale is not supervised
    geometric = both & np.isfinite(log_s)
    assert 4 <= geometric.sum() == both.sum() - 1
    got = float(bot.box_loss(t, torch.from_numpy(truth), scale_weight=0.5, log_scales=torch.from_numpy(log_s)))
    want = want_box + 0.5 * np.mean(np.abs(np.log(cross / cross.T) + 2 * log_s)[geometric])
    assert abs(got - want) < 1e-5
    vectors = rng.normal(size=(5, 4)).astype(np.float32)
    d = np.linalg.norm(vectors[:, None] - vectors[None], axis=-1)
    both = known & known.T
    sym = (np.nan_to_num(truth) + np.nan_to_num(truth).T) / 2
    want_vector = np.mean((sym - 1 + d)[both] ** 2)
    assert abs(float(bot.vector_loss(torch.from_numpy(vectors), torch.from_numpy(truth))) - want_vector) < 1e-5
    np.testing.assert_allclose(bot.vector_overlap(torch.from_numpy(vectors), torch.from_numpy(vectors)).numpy(),
                               np.clip(1 - d, 0, None), atol=1e-5)


def test_fine_tuning_lowers_the_loss(scene: Tuple[Path, Path], tmp_path: Path) -> None:
    """Gradients reach every parameter and a small step lowers the training loss of a batch
    with the ground truth of `overlap` (the loss `train` minimises)."""
    checkpoint = train(scene, "small-box", "--backbone", "small")
    names = (scene[1] / "nso.names.txt").read_text().split()
    truth = torch.from_numpy(np.load(scene[1] / "nso.npy").astype(np.float32))
    net = bot.load(checkpoint)  # eval mode: batch norm on its running statistics, deterministic
    images = net.load_images(frame_paths(scene, names))
    optimiser = torch.optim.SGD(net.parameters(), lr=1e-3)
    before = net.loss(net(images), truth)
    optimiser.zero_grad()
    before.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name
    optimiser.step()
    with torch.no_grad():
        after = net.loss(net(images), truth)
    assert float(after) < float(before.detach())
    # A checkpoint trained with the scale term (`train --scale-weight`, 0.05 by default for a
    # box model) carries its weight, and `net.loss` is then the loss `train` minimised.
    weighted = tmp_path / "scale-weighted"
    shutil.copytree(checkpoint, weighted)
    config = json.loads((weighted / "config.json").read_text())
    assert config["training"]["config"]["scale_weight"] == 0.05 and net.scale_weight == 0.05
    config["training"]["config"]["scale_weight"] = 0.5
    (weighted / "config.json").write_text(json.dumps(config))
    net = bot.load(weighted)
    with torch.no_grad():
        e = net(images)
        assert net.scale_weight == 0.5
        assert float(net.loss(e, truth)) == float(bot.box_loss(e, truth, net.config.volume, 0.5))
        assert float(net.loss(e, truth)) > float(bot.box_loss(e, truth, net.config.volume))


def test_errors_name_the_file(scene: Tuple[Path, Path], tmp_path: Path) -> None:
    checkpoint = train(scene, "small-box", "--backbone", "small")
    with pytest.raises(FileNotFoundError, match="config.json"):
        bot.load(tmp_path)
    broken = tmp_path / "no-weights"
    broken.mkdir()
    shutil.copy(checkpoint / "config.json", broken)
    with pytest.raises(FileNotFoundError, match=re.escape(str(broken / "model.safetensors"))):
        bot.load(broken)
    # A backbone this module does not build is refused by name.
    other = tmp_path / "other-backbone"
    shutil.copytree(checkpoint, other)
    config = json.loads((other / "config.json").read_text())
    config["net"]["backbone"] = "resnet101"
    (other / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="resnet101.*(small|resnet18)") as error:
        bot.load(other)
    assert "config.json" in str(error.value)
    # Weights of another shape (D = 4 in config.json, D = 8 in the file).
    config["net"]["backbone"], config["net"]["dim"] = "small", 4
    (other / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="model.safetensors.*does not fit.*fc1.weight"):
        bot.load(other)
    net = bot.load(checkpoint)
    with pytest.raises(ValueError, match="32×48"):
        net(torch.zeros(1, 3, 64, 48))


def test_docs_example_runs(scene: Tuple[Path, Path], tmp_path: Path) -> None:
    guide = (REPO / "docs" / "src" / "python.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", guide, flags=re.S) if "boxoverlap.torch" in b]
    assert len(blocks) == 1, "docs/src/python.md should have one ```python block with boxoverlap.torch"
    assert len(blocks[0].strip().splitlines()) <= 6
    (tmp_path / "runs" / "box").mkdir(parents=True)
    shutil.copytree(train(scene, "small-box", "--backbone", "small"), tmp_path / "runs" / "box" / "best")
    for name, frame in (("a.png", "frame-000000"), ("b.png", "frame-000001")):
        shutil.copy(scene[0] / "data" / f"{frame}.color.png", tmp_path / name)
    cwd = os.getcwd()
    scope: Dict[str, object] = {}
    try:
        os.chdir(tmp_path)
        exec(compile(blocks[0], "docs/src/python.md", "exec"), scope)
    finally:
        os.chdir(cwd)
    assert isinstance(scope["net"], bot.BoxOverlapNet)


def test_import_without_torch_names_what_to_install() -> None:
    """`import boxoverlap` works where torch is missing (simulated: None in sys.modules makes
    `import torch` fail), and `import boxoverlap.torch` says what to install."""
    script = (
        "import sys\n"
        "sys.modules['torch'] = None\n"
        "import numpy as np, boxoverlap as bo\n"
        "print(bo.nbo((np.zeros(2), np.ones(2)), (np.zeros(2), np.ones(2))))\n"
        "try:\n"
        "    import boxoverlap.torch\n"
        "except ImportError as e:\n"
        "    print('ImportError:', e)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert float(lines[0]) == pytest.approx(1.0)
    assert lines[1].startswith("ImportError: boxoverlap.torch needs PyTorch") and "pip install torch" in lines[1]
    # And torch stays out of a plain `import boxoverlap` where it is installed.
    plain = subprocess.run([sys.executable, "-c", "import sys, boxoverlap; print('torch' in sys.modules)"],
                           capture_output=True, text=True)
    assert plain.stdout.strip() == "False", plain.stderr
