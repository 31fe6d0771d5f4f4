//! The random room: its size, the handheld trajectory's path through it, and furniture
//! placed so that it never blocks that path.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Vector2, Vector3};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::shapes::{Object, Room, Shape};
use super::texture::Texture;

/// Horizontal distance kept between the trajectory and any object, in metres.
const PATH_MARGIN_M: f64 = 0.4;
/// Gap kept between the footprints of floor-standing objects.
const FOOTPRINT_GAP_M: f64 = 0.05;
const COUNTER_DEPTH_M: f64 = 0.6;
const COUNTER_HEIGHT_M: f64 = 0.9;

/// A smooth closed loop (run `TURNS` times) around the middle of the room, with wobbles in
/// radius, height, heading and tilt like a person scanning the room by hand; it mostly looks
/// outwards at the walls and what stands against them.
#[derive(Debug, Clone)]
pub(super) struct Trajectory {
    centre: Vector2<f64>,
    radii: Vector2<f64>,
    start: f64,
    phases: [f64; 8],
}

/// How many times the loop is run over the whole sequence: more than once, so later blocks
/// revisit places seen by earlier ones (as the real 7-Scenes sequence does).
const TURNS: f64 = 1.5;

impl Trajectory {
    fn random(rng: &mut ChaCha8Rng, room: &Room) -> Self {
        let size = room.size();
        let centre = (room.min() + size / 2.0).xy();
        let radii = Vector2::new(
            (size.x / 2.0 - rng.random_range(1.4..1.6)).max(0.6),
            (size.y / 2.0 - rng.random_range(1.3..1.5)).max(0.6),
        );
        Self {
            centre,
            radii,
            start: rng.random_range(0.0..TAU),
            phases: std::array::from_fn(|_| rng.random_range(0.0..TAU)),
        }
    }

    fn wave(&self, i: usize, cycles: f64, s: f64) -> f64 {
        (TAU * cycles * s + self.phases[i]).sin()
    }

    /// Camera centre at progress `s` ∈ [0, 1].
    pub(super) fn position(&self, s: f64) -> Vector3<f64> {
        let theta = self.start + TAU * TURNS * s;
        let rx = self.radii.x + 0.15 * self.wave(0, 2.3, s);
        let ry = self.radii.y + 0.15 * self.wave(1, 3.1, s);
        let z = 1.4 + 0.15 * self.wave(2, 4.7, s) + 0.05 * self.wave(3, 13.0, s);
        Vector3::new(self.centre.x + rx * theta.cos(), self.centre.y + ry * theta.sin(), z)
    }

    /// Viewing direction (unit) and roll (radians) at progress `s`.
    pub(super) fn look(&self, s: f64) -> (Vector3<f64>, f64) {
        let theta = self.start + TAU * TURNS * s;
        let heading = (self.radii.y * theta.cos()).atan2(-self.radii.x * theta.sin());
        // Turned right of the heading (outwards: the loop runs anticlockwise) by an amount
        // that swings slowly, sometimes round to look across the room.
        let yaw = heading - 0.7 * FRAC_PI_2 + 1.2 * self.wave(4, 2.3, s) + 0.3 * self.wave(5, 7.9, s);
        let pitch = -0.25 + 0.18 * self.wave(6, 5.1, s);
        let roll = 0.05 * self.wave(7, 6.3, s);
        (Vector3::new(pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin()), roll)
    }
}

/// A floor footprint, for keeping objects apart and off the path.
#[derive(Debug, Clone, Copy)]
enum Footprint {
    Rect { centre: Vector2<f64>, half: Vector2<f64>, yaw: f64 },
    Disc { centre: Vector2<f64>, radius: f64 },
}

impl Footprint {
    fn signed_distance(&self, p: &Vector2<f64>) -> f64 {
        match *self {
            Self::Rect { centre, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                let v = p - centre;
                let q = Vector2::new((c * v.x + s * v.y).abs() - half.x, (-s * v.x + c * v.y).abs() - half.y);
                q.map(|x| x.max(0.0)).norm() + q.max().min(0.0)
            }
            Self::Disc { centre, radius } => (p - centre).norm() - radius,
        }
    }

    /// Points covering the footprint (boundary and inside), for overlap tests.
    fn samples(&self) -> Vec<Vector2<f64>> {
        const N: usize = 7;
        let grid = (0..N).flat_map(|i| {
            (0..N)
                .map(move |j| (i as f64 / (N - 1) as f64 * 2.0 - 1.0, j as f64 / (N - 1) as f64 * 2.0 - 1.0))
        });
        match *self {
            Self::Rect { centre, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                grid.map(|(a, b)| {
                    let (x, y) = (a * half.x, b * half.y);
                    centre + Vector2::new(c * x - s * y, s * x + c * y)
                })
                .collect()
            }
            Self::Disc { centre, radius } => grid
                .filter(|(a, b)| a * a + b * b <= 1.0)
                .chain((0..16).map(|k| ((k as f64 * TAU / 16.0).cos(), (k as f64 * TAU / 16.0).sin())))
                .map(|(a, b)| centre + Vector2::new(a, b) * radius)
                .collect(),
        }
    }

    fn overlaps(&self, other: &Footprint) -> bool {
        self.samples().iter().any(|p| other.signed_distance(p) < FOOTPRINT_GAP_M)
            || other.samples().iter().any(|p| self.signed_distance(p) < FOOTPRINT_GAP_M)
    }
}

/// Places furniture and keeps track of what is taken.
struct Furnisher<'a> {
    rng: &'a mut ChaCha8Rng,
    room: &'a Room,
    path: Vec<Vector2<f64>>,
    taken: Vec<Footprint>,
    objects: Vec<Object>,
}

impl Furnisher<'_> {
    fn texture(&mut self) -> Texture {
        Texture::random(self.rng.random())
    }

    /// Whether a floor footprint is inside the room, clear of the path and of other objects.
    fn fits(&self, fp: &Footprint) -> bool {
        let (lo, hi) = (self.room.min().xy(), self.room.max().xy());
        let inside = fp
            .samples()
            .iter()
            .all(|p| p.x >= lo.x - 1e-9 && p.y >= lo.y - 1e-9 && p.x <= hi.x + 1e-9 && p.y <= hi.y + 1e-9);
        inside
            && self.path.iter().all(|p| fp.signed_distance(p) >= PATH_MARGIN_M)
            && self.taken.iter().all(|t| !fp.overlaps(t))
    }

    fn add_cuboid(&mut self, centre: Vector3<f64>, half: Vector3<f64>, yaw: f64) {
        let texture = self.texture();
        self.objects.push(Object::new(Shape::Cuboid { centre, half, yaw }, texture));
    }

    fn add_cylinder(&mut self, axis: Vector2<f64>, radius: f64, z_min: f64, z_max: f64) {
        let texture = self.texture();
        self.objects.push(Object::new(Shape::Cylinder { axis, radius, z_min, z_max }, texture));
    }

    /// Places a floor footprint drawn by `draw` (up to `tries` times); returns it if it fits.
    fn place(
        &mut self,
        tries: usize,
        mut draw: impl FnMut(&mut ChaCha8Rng) -> Footprint,
    ) -> Option<Footprint> {
        for _ in 0..tries {
            let fp = draw(self.rng);
            if self.fits(&fp) {
                self.taken.push(fp);
                return Some(fp);
            }
        }
        None
    }

    /// Small boxes and jars standing on a horizontal top at height `z` covering the local
    /// rectangle `half` around `centre`, turned by `yaw`.
    fn clutter(&mut self, centre: Vector2<f64>, half: Vector2<f64>, yaw: f64, z: f64, count: usize) {
        let (s, c) = yaw.sin_cos();
        for _ in 0..count {
            let size = Vector2::new(self.rng.random_range(0.08..0.2), self.rng.random_range(0.08..0.18));
            let room_x = (half.x - size.x).max(0.0);
            let room_y = (half.y - size.y).max(0.0);
            let (x, y) = (self.rng.random_range(-room_x..=room_x), self.rng.random_range(-room_y..=room_y));
            let at = centre + Vector2::new(c * x - s * y, s * x + c * y);
            let height = self.rng.random_range(0.1..0.4);
            if self.rng.random_bool(0.6) {
                let turn = yaw + self.rng.random_range(-0.6..0.6);
                self.add_cuboid(
                    Vector3::new(at.x, at.y, z + height / 2.0),
                    Vector3::new(size.x, size.y, height / 2.0),
                    turn,
                );
            } else {
                self.add_cylinder(at, size.y.min(size.x), z, z + height);
            }
        }
    }

    /// Kitchen counters along two to four walls, with wall cupboards above and clutter on top.
    fn counters(&mut self) {
        let room = self.room;
        let hi = room.max();
        let mut walls = [0, 1, 2, 3];
        walls.shuffle(self.rng);
        let count = self.rng.random_range(2..=4);
        for wall in walls.into_iter().take(count) {
            let placed = self.place(30, |rng| {
                let length = rng.random_range(1.2..3.0);
                against_wall(rng, room, wall, length, COUNTER_DEPTH_M)
            });
            let Some(Footprint::Rect { centre, half, .. }) = placed else { continue };
            self.add_cuboid(
                Vector3::new(centre.x, centre.y, COUNTER_HEIGHT_M / 2.0),
                Vector3::new(half.x, half.y, COUNTER_HEIGHT_M / 2.0),
                0.0,
            );
            if self.rng.random_bool(0.6) {
                // A wall cupboard, shallower than the counter, hung 0.55 m above it.
                let depth = 0.35;
                let shift = (COUNTER_DEPTH_M - depth) / 2.0;
                let (c, h) = match wall {
                    0 => (centre - Vector2::new(0.0, shift), Vector2::new(half.x, depth / 2.0)),
                    1 => (centre + Vector2::new(0.0, shift), Vector2::new(half.x, depth / 2.0)),
                    2 => (centre - Vector2::new(shift, 0.0), Vector2::new(depth / 2.0, half.y)),
                    _ => (centre + Vector2::new(shift, 0.0), Vector2::new(depth / 2.0, half.y)),
                };
                let (bottom, top) = (COUNTER_HEIGHT_M + 0.55, (COUNTER_HEIGHT_M + 1.3).min(hi.z - 0.2));
                self.add_cuboid(
                    Vector3::new(c.x, c.y, (bottom + top) / 2.0),
                    Vector3::new(h.x, h.y, (top - bottom) / 2.0),
                    0.0,
                );
            }
            let count = self.rng.random_range(1..=3);
            self.clutter(centre, half, 0.0, COUNTER_HEIGHT_M, count);
        }
    }

    /// Tall units (a fridge, a larder) against the walls.
    fn tall_units(&mut self) {
        let room = self.room;
        for _ in 0..self.rng.random_range(1..=2) {
            let placed = self.place(30, |rng| {
                let wall = rng.random_range(0..4);
                let (width, depth) = (rng.random_range(0.6..0.9), rng.random_range(0.6..0.7));
                against_wall(rng, room, wall, width, depth)
            });
            if let Some(Footprint::Rect { centre, half, .. }) = placed {
                let height = self.rng.random_range(1.8..2.1f64).min(room.max().z - 0.1);
                self.add_cuboid(
                    Vector3::new(centre.x, centre.y, height / 2.0),
                    Vector3::new(half.x, half.y, height / 2.0),
                    0.0,
                );
            }
        }
    }

    /// A table near the middle of the room (inside the loop), with things on it.
    fn table(&mut self) {
        let middle = (self.room.min() + self.room.size() / 2.0).xy();
        let placed = self.place(40, |rng| Footprint::Rect {
            centre: middle + Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3)),
            half: Vector2::new(rng.random_range(0.35..0.75), rng.random_range(0.25..0.45)),
            yaw: rng.random_range(0.0..PI),
        });
        let Some(Footprint::Rect { centre, half, yaw }) = placed else { return };
        let (top, thickness) = (self.rng.random_range(0.72..0.78), 0.04);
        self.add_cuboid(
            Vector3::new(centre.x, centre.y, top - thickness / 2.0),
            Vector3::new(half.x, half.y, thickness / 2.0),
            yaw,
        );
        let (s, c) = yaw.sin_cos();
        let leg = 0.025;
        for (a, b) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
            let (x, y) = (a * (half.x - 2.0 * leg), b * (half.y - 2.0 * leg));
            let at = centre + Vector2::new(c * x - s * y, s * x + c * y);
            let h = (top - thickness) / 2.0;
            self.add_cuboid(Vector3::new(at.x, at.y, h), Vector3::new(leg, leg, h), yaw);
        }
        let count = self.rng.random_range(1..=3);
        self.clutter(centre, half, yaw, top, count);
    }

    /// Floor-to-ceiling pillars.
    fn pillars(&mut self) {
        let (lo, hi) = (self.room.min(), self.room.max());
        for _ in 0..self.rng.random_range(1..=2) {
            let placed = self.place(40, |rng| Footprint::Disc {
                centre: Vector2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y)),
                radius: rng.random_range(0.12..0.25),
            });
            if let Some(Footprint::Disc { centre, radius }) = placed {
                self.add_cylinder(centre, radius, lo.z, hi.z);
            }
        }
    }

    /// Crates turned at random, some with a smaller crate on top, and round bins.
    fn crates_and_bins(&mut self) {
        let (lo, hi) = (self.room.min(), self.room.max());
        for _ in 0..self.rng.random_range(3..=6) {
            let placed = self.place(30, |rng| Footprint::Rect {
                centre: Vector2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y)),
                half: Vector2::new(rng.random_range(0.15..0.35), rng.random_range(0.15..0.35)),
                yaw: rng.random_range(0.0..PI),
            });
            let Some(Footprint::Rect { centre, half, yaw }) = placed else { continue };
            let height = self.rng.random_range(0.3..1.0);
            self.add_cuboid(
                Vector3::new(centre.x, centre.y, lo.z + height / 2.0),
                Vector3::new(half.x, half.y, height / 2.0),
                yaw,
            );
            if self.rng.random_bool(0.4) {
                let scale = self.rng.random_range(0.5..0.8);
                let top = self.rng.random_range(0.2..0.5);
                let turn = yaw + self.rng.random_range(-0.5..0.5);
                let z = lo.z + height + top / 2.0;
                self.add_cuboid(
                    Vector3::new(centre.x, centre.y, z),
                    Vector3::new(half.x * scale, half.y * scale, top / 2.0),
                    turn,
                );
            }
        }
        for _ in 0..self.rng.random_range(1..=2) {
            let placed = self.place(30, |rng| Footprint::Disc {
                centre: Vector2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y)),
                radius: rng.random_range(0.15..0.25),
            });
            if let Some(Footprint::Disc { centre, radius }) = placed {
                let height = self.rng.random_range(0.4..0.8);
                self.add_cylinder(centre, radius, lo.z, lo.z + height);
            }
        }
    }
}

/// A random footprint `length` long and `depth` deep, flush against wall 0 (y-min), 1
/// (y-max), 2 (x-min) or 3 (x-max).
fn against_wall(rng: &mut ChaCha8Rng, room: &Room, wall: usize, length: f64, depth: f64) -> Footprint {
    let (lo, hi) = (room.min(), room.max());
    let along_x = wall < 2;
    let (start, end) = if along_x { (lo.x, hi.x) } else { (lo.y, hi.y) };
    let length = length.min(end - start);
    let mid = rng.random_range(start + length / 2.0..=end - length / 2.0);
    let across = match wall {
        0 => lo.y + depth / 2.0,
        1 => hi.y - depth / 2.0,
        2 => lo.x + depth / 2.0,
        _ => hi.x - depth / 2.0,
    };
    let (centre, half) = if along_x {
        (Vector2::new(mid, across), Vector2::new(length / 2.0, depth / 2.0))
    } else {
        (Vector2::new(across, mid), Vector2::new(depth / 2.0, length / 2.0))
    };
    Footprint::Rect { centre, half, yaw: 0.0 }
}

/// A random kitchen-sized room (about 6 × 5 × 3 m), the trajectory through it and its
/// furniture.
pub(super) fn generate(rng: &mut ChaCha8Rng) -> (Room, Vec<Object>, Trajectory) {
    let size =
        Vector3::new(rng.random_range(5.5..7.0), rng.random_range(4.5..5.5), rng.random_range(2.6..3.1));
    let textures = std::array::from_fn(|_| Texture::random(rng.random()));
    let room = Room::new(Vector3::zeros(), size, textures);
    let trajectory = Trajectory::random(rng, &room);
    // The path sampled densely: objects keep their distance from every sample.
    let path = (0..=600).map(|k| trajectory.position(k as f64 / 600.0).xy()).collect();
    let mut furnisher = Furnisher { rng, room: &room, path, taken: Vec::new(), objects: Vec::new() };
    furnisher.counters();
    furnisher.tall_units();
    furnisher.table();
    furnisher.pillars();
    furnisher.crates_and_bins();
    let objects = furnisher.objects;
    (room, objects, trajectory)
}
