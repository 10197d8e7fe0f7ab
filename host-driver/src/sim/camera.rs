//! The D415-like depth camera, rendered by ray casting (`parry3d-f64`, its BVH) against the
//! scene's solids at the camera pose of capture.
//!
//! - Intrinsics at full resolution come from the scene (848×480 for the D415). The default
//!   renders one ray per decimated pixel, through the center of its `d×d` block; `full_res`
//!   renders every pixel and decimates as librealsense does for factors 2–3: the median of the
//!   non-zero depths of each block (the upper median when their number is even).
//! - The decimated image is `w/d × h/d` (integer division), padded to a multiple of 4 in each
//!   dimension as librealsense pads it: 848×480 / 3 → 282×160 real, 284×160 stored; padded
//!   pixels are invalid (depth 0) and give no point.
//! - Depth z (along the view axis) outside `[near, far]` is invalid; seeded noise σ = k z² is
//!   added, and a seeded fraction of pixels drops out. Rows draw from their own seeded stream,
//!   so the image is the same whatever the number of render threads.
//! - The stem flag is the hit solid's flag (the red stem in the lab).
//! - Points are deprojected with the noisy depth, then transformed to the world frame with the
//!   camera pose that the host believes in (the measured joints at capture) and pushed into a
//!   [`precut_core::cloud::Frame`].
//! - Campaign perturbations (issue 10): [`hand_eye_error`] is how the real camera sits on the
//!   tool with respect to the {C} the configuration believes (the image is rendered from the
//!   true pose, the points are put in the world with the believed one); [`FrameLoss`] loses
//!   whole frames between the camera and the controller (a USB or network drop).

use crate::sim::rng::{self, Stream};
use nalgebra::Isometry3;
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Shape, Triangle};
use precut_core::cloud::Frame;
use precut_core::Vec3;

use crate::sim::scene;

fn gv(v: &Vec3) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn gpose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        gv(&iso.translation.vector),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w).normalize(),
    )
}

/// What a solid is, for the stem flag and for the figures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Stem,
    Bunch,
    Leaf,
    Rod,
    Box,
    Gripper,
    ArmLink,
}

/// One solid of the scene at the current instant.
#[derive(Clone, Debug)]
pub enum Solid {
    Capsule {
        a: Vec3,
        b: Vec3,
        r: f64,
        kind: Kind,
    },
    Ball {
        c: Vec3,
        r: f64,
        kind: Kind,
    },
    /// A leaf: a flat five-lobed disk (rim radius r (0.85 + 0.15 cos 5φ)) of center `c` and
    /// unit normal `n`, drawn as a fan of [`LEAF_TRIANGLES`] triangles (exact two-sided ray
    /// casts; a cylinder would need GJK per ray, ~20× slower).
    Disk {
        c: Vec3,
        n: Vec3,
        r: f64,
        kind: Kind,
    },
    Cuboid {
        pose: Isometry3<f64>,
        half: Vec3,
        kind: Kind,
    },
}

/// Longest capsule piece [m]: a 2 m wire becomes 25 pieces with 4 cm bounding spheres.
pub const PIECE: f64 = 0.08;
/// Largest box piece half-side [m].
pub const PIECE_BOX: f64 = 0.25;

/// Triangles of one leaf's fan.
pub const LEAF_TRIANGLES: usize = 15;

enum Prim {
    Capsule(Capsule),
    Ball(Ball, Pose),
    Tri(Triangle),
    Cuboid(Cuboid, Pose),
}

impl Prim {
    fn cast(&self, ray: &Ray, max_toi: f64) -> Option<f64> {
        match self {
            Prim::Capsule(c) => c.cast_local_ray(ray, max_toi, true),
            Prim::Ball(b, p) => b.cast_local_ray(&ray.translate_by(-p.translation), max_toi, true),
            Prim::Tri(t) => t.cast_local_ray(ray, max_toi, true),
            Prim::Cuboid(c, p) => c.cast_ray(p, ray, max_toi, true),
        }
    }
    fn aabb(&self) -> Aabb {
        match self {
            Prim::Capsule(c) => c.compute_aabb(&Pose::IDENTITY),
            Prim::Ball(b, p) => b.compute_aabb(p),
            Prim::Tri(t) => t.compute_aabb(&Pose::IDENTITY),
            Prim::Cuboid(c, p) => c.compute_aabb(p),
        }
    }
    fn distance_to_point(&self, p: &Vec3) -> f64 {
        use parry3d_f64::query::PointQuery;
        let q = gv(p);
        match self {
            Prim::Capsule(c) => c.distance_to_point(&Pose::IDENTITY, q, true),
            Prim::Ball(b, ps) => b.distance_to_point(ps, q, true),
            Prim::Tri(t) => t.distance_to_point(&Pose::IDENTITY, q, true),
            Prim::Cuboid(c, ps) => c.distance_to_point(ps, q, true),
        }
    }
}

/// The scene's solids with their BVH, rebuilt for each frame (things move).
pub struct Geometry {
    prims: Vec<Prim>,
    kinds: Vec<Kind>,
    bvh: Bvh,
}

impl Geometry {
    pub fn new(solids: &[Solid]) -> Self {
        let mut prims = Vec::with_capacity(solids.len());
        let mut kinds = Vec::with_capacity(solids.len());
        for s in solids {
            let (p, k) = match s {
                Solid::Disk { c, n, r, kind } => {
                    let n = n.normalize();
                    let mut u = n.cross(&Vec3::z());
                    if u.norm() < 1e-6 {
                        u = n.cross(&Vec3::x());
                    }
                    let u = u.normalize();
                    let w = n.cross(&u);
                    let rim = |k: usize| {
                        let phi = 2.0 * core::f64::consts::PI * k as f64 / LEAF_TRIANGLES as f64;
                        let rho = r * (0.85 + 0.15 * libm::cos(5.0 * phi));
                        c + (u * libm::cos(phi) + w * libm::sin(phi)) * rho
                    };
                    for k in 0..LEAF_TRIANGLES {
                        prims.push(Prim::Tri(Triangle::new(
                            gv(c),
                            gv(&rim(k)),
                            gv(&rim(k + 1)),
                        )));
                        kinds.push(*kind);
                    }
                    continue;
                }
                Solid::Capsule { a, b, r, kind } => {
                    // Long capsules (wires, the branch) in pieces of ≤ PIECE: the union is the
                    // same solid, and each piece has a small bounding sphere for the culling.
                    let n = ((b - a).norm() / PIECE).ceil().max(1.0) as usize;
                    for k in 0..n {
                        let p0 = a + (b - a) * (k as f64 / n as f64);
                        let p1 = a + (b - a) * ((k + 1) as f64 / n as f64);
                        prims.push(Prim::Capsule(Capsule::new(gv(&p0), gv(&p1), *r)));
                        kinds.push(*kind);
                    }
                    continue;
                }
                Solid::Ball { c, r, kind } => (
                    Prim::Ball(Ball::new(*r), Pose::from_translation(gv(c))),
                    *kind,
                ),
                Solid::Cuboid { pose, half, kind } => {
                    // Large boxes (floor, walls) in pieces of ≤ 2·PIECE_BOX per side.
                    let n = half.map(|h| ((2.0 * h) / (2.0 * PIECE_BOX)).ceil().max(1.0) as usize);
                    let hp = Vec3::new(
                        half.x / n.x as f64,
                        half.y / n.y as f64,
                        half.z / n.z as f64,
                    );
                    for i in 0..n.x {
                        for j in 0..n.y {
                            for k in 0..n.z {
                                let off = Vec3::new(
                                    -half.x + (2 * i + 1) as f64 * hp.x,
                                    -half.y + (2 * j + 1) as f64 * hp.y,
                                    -half.z + (2 * k + 1) as f64 * hp.z,
                                );
                                let piece = pose * nalgebra::Translation3::from(off);
                                prims.push(Prim::Cuboid(Cuboid::new(gv(&hp)), gpose(&piece)));
                                kinds.push(*kind);
                            }
                        }
                    }
                    continue;
                }
            };
            prims.push(p);
            kinds.push(k);
        }
        let aabbs: Vec<Aabb> = prims.iter().map(Prim::aabb).collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);
        Geometry { prims, kinds, bvh }
    }

    /// The first hit along `origin + t dir`, t ≤ `max_t`: (t, kind).
    pub fn cast(&self, origin: &Vec3, dir: &Vec3, max_t: f64) -> Option<(f64, Kind)> {
        if self.prims.is_empty() {
            return None;
        }
        let ray = Ray::new(gv(origin), gv(dir));
        self.bvh
            .cast_ray(&ray, max_t, |i, best| {
                self.prims.get(i as usize).and_then(|p| p.cast(&ray, best))
            })
            .and_then(|(i, t)| self.kinds.get(i as usize).map(|k| (t, *k)))
    }

    /// Candidate lists for the rays of one view: every ray leaves the camera center `origin`,
    /// so a solid can be hit by a ray of a tile of the image only if its bounding sphere meets
    /// the tile's cone of rays. The ray grid: ray (i, j) passes through the full-resolution
    /// pixel (i·step + offset, j·step + offset); tiles are `tile × tile` rays. Each list is
    /// sorted by the distance from the camera to the bounding sphere, so that a ray stops
    /// testing once the next solid cannot be nearer than its hit. Exact (conservative culling
    /// only): a ray hits what the BVH query [`Geometry::cast`] hits (tested).
    #[allow(clippy::too_many_arguments)]
    pub fn tile_index(
        &self,
        origin: &Vec3,
        rot: &nalgebra::Rotation3<f64>,
        cam: &scene::Camera,
        step: f64,
        offset: f64,
        nx: usize,
        ny: usize,
        tile: usize,
    ) -> TileIndex {
        let tile = tile.max(1);
        let (tx, ty) = (nx.div_ceil(tile), ny.div_ceil(tile));
        let dir = |i: usize, j: usize| {
            let x = i as f64 * step + offset;
            let y = j as f64 * step + offset;
            Vec3::new((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0).normalize()
        };
        // Per solid: (unit center direction, cos γ, sin γ, near distance, inside).
        let spheres: Vec<(Vec3, f64, f64, f64, bool)> = self
            .prims
            .iter()
            .map(|p| {
                let bb = p.aabb();
                let cw = Vec3::new(
                    0.5 * (bb.mins.x + bb.maxs.x),
                    0.5 * (bb.mins.y + bb.maxs.y),
                    0.5 * (bb.mins.z + bb.maxs.z),
                );
                let rho = 0.5
                    * Vec3::new(
                        bb.maxs.x - bb.mins.x,
                        bb.maxs.y - bb.mins.y,
                        bb.maxs.z - bb.mins.z,
                    )
                    .norm()
                    * (1.0 + 1e-9)
                    + 1e-12;
                let c = rot.inverse() * (cw - origin);
                let dist = c.norm();
                if dist <= rho {
                    (Vec3::z(), -1.0, 0.0, 0.0, true)
                } else {
                    let sg = rho / dist;
                    (c / dist, libm::sqrt(1.0 - sg * sg), sg, dist - rho, false)
                }
            })
            .collect();
        let mut lists = Vec::with_capacity(tx * ty);
        for b in 0..ty {
            for a in 0..tx {
                let (i0, i1) = (a * tile, ((a + 1) * tile).min(nx) - 1);
                let (j0, j1) = (b * tile, ((b + 1) * tile).min(ny) - 1);
                let axis = (dir(i0, j0) + dir(i1, j0) + dir(i0, j1) + dir(i1, j1)).normalize();
                let cos_beta = [dir(i0, j0), dir(i1, j0), dir(i0, j1), dir(i1, j1)]
                    .iter()
                    .map(|d| d.dot(&axis))
                    .fold(1.0, f64::min)
                    .clamp(-1.0, 1.0);
                // A little slack against rounding of the corner directions.
                let beta = libm::acos(cos_beta) + 1e-7;
                let (cb, sb) = (libm::cos(beta), libm::sin(beta));
                let mut list: Vec<(u32, f64)> = Vec::new();
                for (k, (c, cg, sg, near, inside)) in spheres.iter().enumerate() {
                    // Candidate iff angle(axis, c) ≤ β + γ.
                    let hit = *inside || {
                        let cos_sum = cb * cg - sb * sg;
                        let sin_sum = sb * cg + cb * sg;
                        sin_sum < 0.0 || axis.dot(c) >= cos_sum
                    };
                    if hit {
                        list.push((k as u32, *near));
                    }
                }
                list.sort_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
                lists.push(list);
            }
        }
        TileIndex {
            tiles_x: tx,
            tile,
            lists,
        }
    }

    /// The first hit among `list` (a [`TileIndex`] list) along `origin + t dir`, t ≤ `max_t`.
    pub fn cast_listed(
        &self,
        list: &[(u32, f64)],
        origin: &Vec3,
        dir: &Vec3,
        max_t: f64,
    ) -> Option<(f64, Kind)> {
        let ray = Ray::new(gv(origin), gv(dir));
        let len = dir.norm();
        let mut best: Option<(f64, u32)> = None;
        for (k, near) in list {
            let bound = best.map_or(max_t, |b| b.0);
            if *near > bound * len {
                break;
            }
            if let Some(t) = self
                .prims
                .get(*k as usize)
                .and_then(|p| p.cast(&ray, bound))
            {
                if best.is_none_or(|b| t < b.0) {
                    best = Some((t, *k));
                }
            }
        }
        best.and_then(|(t, k)| self.kinds.get(k as usize).map(|kind| (t, *kind)))
    }

    /// Smallest distance from `p` to any solid whose kind passes `keep` [m] (∞ when none).
    pub fn distance(&self, p: &Vec3, keep: impl Fn(Kind) -> bool) -> f64 {
        self.prims
            .iter()
            .zip(&self.kinds)
            .filter(|(_, k)| keep(**k))
            .map(|(pr, _)| pr.distance_to_point(p))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Per-tile candidate solids of one view (see [`Geometry::tile_index`]).
pub struct TileIndex {
    tiles_x: usize,
    tile: usize,
    lists: Vec<Vec<(u32, f64)>>,
}

impl TileIndex {
    /// The candidates of ray (i, j).
    pub fn list(&self, i: usize, j: usize) -> &[(u32, f64)] {
        self.lists
            .get((j / self.tile) * self.tiles_x + i / self.tile)
            .map_or(&[], |l| l.as_slice())
    }
}

/// One decimated depth image: depth z [m] (0 = invalid) and the stem flag, row-major,
/// `width × height` = the padded size.
#[derive(Clone, Debug, Default)]
pub struct DepthImage {
    pub width: usize,
    pub height: usize,
    /// Columns/rows that carry data; the rest is librealsense padding.
    pub real_width: usize,
    pub real_height: usize,
    pub depth: Vec<f32>,
    pub stem: Vec<bool>,
}

impl crate::report::figures::DepthPicture for DepthImage {
    fn depth_view(&self) -> crate::report::figures::DepthView<'_> {
        crate::report::figures::DepthView {
            width: self.width,
            height: self.height,
            depth: &self.depth,
            stem: &self.stem,
        }
    }
}

impl DepthImage {
    /// Number of valid stem pixels.
    pub fn stem_pixels(&self) -> usize {
        self.depth
            .iter()
            .zip(&self.stem)
            .filter(|(z, s)| **z > 0.0 && **s)
            .count()
    }
}

/// The hand–eye calibration error as the transform from the believed {C} to the true camera
/// frame: a displacement `t` [m] and a rotation vector `r` (axis × angle) [rad], both in the
/// believed {C}: `true = believed · Δ`, `Δ = T(t) R(r)`. `None` when both are zero (no error,
/// so the nominal run does not even multiply by an identity).
pub fn hand_eye_error(t: &[f64; 3], r: &[f64; 3]) -> Option<Isometry3<f64>> {
    if *t == [0.0; 3] && *r == [0.0; 3] {
        return None;
    }
    Some(Isometry3::new(
        Vec3::new(t[0], t[1], t[2]),
        Vec3::new(r[0], r[1], r[2]),
    ))
}

/// Whole frames lost on the way to the controller, each with probability `rate`, drawn per
/// frame from the run's seed on a stream of its own (so the depth noise of the frames that do
/// arrive is the same as without losses).
#[derive(Clone, Debug)]
pub struct FrameLoss {
    rate: f64,
    rng: rand_chacha::ChaCha8Rng,
}

impl FrameLoss {
    /// `None` when `rate` is 0.
    pub fn new(rate: f64, seed: u64) -> Option<Self> {
        (rate > 0.0).then(|| FrameLoss {
            rate,
            rng: rng::stream(seed, Stream::FrameDrop, 0),
        })
    }
    /// Whether the next frame is lost (one draw per captured frame).
    pub fn lost(&mut self) -> bool {
        rng::uniform(&mut self.rng) < self.rate
    }
}

/// Rays per tile side of the culling index (8 × 8 rays: small enough that a tile's cone is
/// narrow, large enough that building the lists costs less than the rays).
pub const TILE: usize = 8;

/// The camera model.
#[derive(Clone, Debug)]
pub struct DepthCamera {
    pub model: scene::Camera,
    /// Render threads (the result does not depend on it).
    pub threads: usize,
    /// Cast every ray through the BVH instead of the tile lists (the reference; slower).
    pub use_bvh: bool,
}

/// Why a pixel is dropped, or its (z, stem) when valid.
#[allow(clippy::too_many_arguments)]
fn shade(
    geo: &Geometry,
    list: &[(u32, f64)],
    cam: &scene::Camera,
    origin: &Vec3,
    rot: &nalgebra::Rotation3<f64>,
    x: f64,
    y: f64,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> (f32, bool) {
    let d_c = Vec3::new((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0);
    let d_w = rot * d_c;
    let hit = if list.first().is_some_and(|l| l.0 == u32::MAX) {
        geo.cast(origin, &d_w, cam.far)
    } else {
        geo.cast_listed(list, origin, &d_w, cam.far)
    };
    let Some((z, kind)) = hit else {
        return (0.0, false);
    };
    if z < cam.near || z > cam.far || rng::uniform(rng) < cam.dropout {
        return (0.0, false);
    }
    let u1 = 1.0 - rng::uniform(rng);
    let u2 = rng::uniform(rng);
    let n = libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(2.0 * core::f64::consts::PI * u2);
    let zn = z + cam.noise_z2 * z * z * n;
    if zn <= 0.0 {
        return (0.0, false);
    }
    (zn as f32, kind == Kind::Stem)
}

/// Flying pixels at depth edges (issue 14, the D415 profile): a valid pixel whose right or
/// lower neighbour is valid and differs in depth by more than `edge` [m] reads, with
/// probability `p`, a depth drawn uniformly between its own and the neighbour's (the stereo
/// matcher's window straddles the edge). One pass in row order from the frame's own stream,
/// on the original depths, so it is deterministic whatever the render threads.
fn flying_pixels(img: &mut DepthImage, edge: f64, p: f64, seed: u64, frame_index: u64) {
    let mut r = rng::stream(seed, Stream::FlyingPixels, frame_index);
    let src = img.depth.clone();
    let (w, h) = (img.real_width, img.real_height);
    for v in 0..h {
        for u in 0..w {
            let i = v * img.width + u;
            let z = src[i];
            if z <= 0.0 {
                continue;
            }
            let right = (u + 1 < w).then(|| src[i + 1]);
            let down = (v + 1 < h).then(|| src[i + img.width]);
            let far = [right, down]
                .into_iter()
                .flatten()
                .filter(|zn| *zn > 0.0 && ((*zn - z) as f64).abs() > edge)
                .fold(None, |acc: Option<f32>, zn| match acc {
                    Some(a) if (a - z).abs() >= (zn - z).abs() => Some(a),
                    _ => Some(zn),
                });
            if let Some(zn) = far {
                if rng::uniform(&mut r) < p {
                    let a = rng::uniform(&mut r) as f32;
                    img.depth[i] = z + a * (zn - z);
                }
            }
        }
    }
}

/// The host's flying-pixel filter (issue 14) [m]: a pixel whose depth lies between those of
/// two opposite neighbours (left/right or up/down) and more than this from each is a mixture
/// of two surfaces, not a surface, and is dropped. A true edge pixel lies on one of the two
/// surfaces (within the depth noise, < 1 mm at the task's 0.35 m), so it is kept; a flying
/// pixel within this of a surface stays and counts as that surface's noise.
pub const FLYING_PIXEL_GAP_M: f64 = 0.01;

/// Whether pixel (u, v) of `img` is a flying pixel by [`FLYING_PIXEL_GAP_M`]. O(1).
pub fn is_flying(img: &DepthImage, u: usize, v: usize) -> bool {
    let at = |u: usize, v: usize| img.depth[v * img.width + u] as f64;
    let z = at(u, v);
    let between = |a: f64, b: f64| {
        a > 0.0 && b > 0.0 && z > a.min(b) + FLYING_PIXEL_GAP_M && z < a.max(b) - FLYING_PIXEL_GAP_M
    };
    (u > 0 && u + 1 < img.real_width && between(at(u - 1, v), at(u + 1, v)))
        || (v > 0 && v + 1 < img.real_height && between(at(u, v - 1), at(u, v + 1)))
}

impl DepthCamera {
    pub fn new(model: &scene::Camera) -> Self {
        DepthCamera {
            model: model.clone(),
            threads: 2,
            use_bvh: false,
        }
    }

    /// (real, padded) decimated size.
    pub fn decimated_size(&self) -> ((usize, usize), (usize, usize)) {
        let d = self.model.decimation as usize;
        let rw = self.model.width as usize / d;
        let rh = self.model.height as usize / d;
        let pad = |n: usize| n.div_ceil(4) * 4;
        ((rw, rh), (pad(rw), pad(rh)))
    }

    /// Renders the decimated image seen from the true camera pose `pose_c` ({C} in {0}) of
    /// frame number `frame_index`, with the run's `seed`.
    pub fn render(
        &self,
        geo: &Geometry,
        pose_c: &Isometry3<f64>,
        seed: u64,
        frame_index: u64,
        full_res: bool,
    ) -> DepthImage {
        let ((rw, rh), (pw, ph)) = self.decimated_size();
        let d = self.model.decimation as usize;
        let mut img = DepthImage {
            width: pw,
            height: ph,
            real_width: rw,
            real_height: rh,
            depth: vec![0.0; pw * ph],
            stem: vec![false; pw * ph],
        };
        let origin = pose_c.translation.vector;
        let rot = pose_c.rotation.to_rotation_matrix();
        let cam = &self.model;
        let (step, offset, nx, ny) = if full_res {
            (1.0, 0.0, rw * d, rh * d)
        } else {
            (d as f64, 0.5 * (d as f64 - 1.0), rw, rh)
        };
        let tiles = geo.tile_index(&origin, &rot, cam, step, offset, nx, ny, TILE);
        let bvh_only = [(u32::MAX, 0.0)];
        let list = |i: usize, j: usize| {
            if self.use_bvh {
                &bvh_only[..]
            } else {
                tiles.list(i, j)
            }
        };
        let render_row = |v: usize, depth: &mut [f32], stem: &mut [bool]| {
            let mut r = rng::stream(seed, Stream::Depth, frame_index * 65_536 + v as u64);
            if !full_res {
                for u in 0..rw {
                    let x = (u * d) as f64 + 0.5 * (d as f64 - 1.0);
                    let y = (v * d) as f64 + 0.5 * (d as f64 - 1.0);
                    let (z, s) = shade(geo, list(u, v), cam, &origin, &rot, x, y, &mut r);
                    depth[u] = z;
                    stem[u] = s;
                }
            } else {
                let mut block: Vec<(f32, bool)> = Vec::with_capacity(d * d);
                let mut row_px: Vec<Vec<(f32, bool)>> = vec![vec![(0.0, false); rw * d]; d];
                for (dy, row) in row_px.iter_mut().enumerate() {
                    for (x, px) in row.iter_mut().enumerate() {
                        *px = shade(
                            geo,
                            list(x, v * d + dy),
                            cam,
                            &origin,
                            &rot,
                            x as f64,
                            (v * d + dy) as f64,
                            &mut r,
                        );
                    }
                }
                for u in 0..rw {
                    block.clear();
                    for row in &row_px {
                        for px in &row[u * d..u * d + d] {
                            if px.0 > 0.0 {
                                block.push(*px);
                            }
                        }
                    }
                    if block.is_empty() {
                        continue;
                    }
                    block.sort_by(|a, b| a.0.total_cmp(&b.0));
                    let m = block[block.len() / 2];
                    depth[u] = m.0;
                    stem[u] = m.1;
                }
            }
        };
        let threads = self.threads.clamp(1, 16);
        let rows_per = rh.div_ceil(threads).max(1);
        let (depth_real, _) = img.depth.split_at_mut(rh * pw);
        let (stem_real, _) = img.stem.split_at_mut(rh * pw);
        std::thread::scope(|s| {
            for (ci, (dch, sch)) in depth_real
                .chunks_mut(rows_per * pw)
                .zip(stem_real.chunks_mut(rows_per * pw))
                .enumerate()
            {
                let render_row = &render_row;
                s.spawn(move || {
                    for (k, (drow, srow)) in dch.chunks_mut(pw).zip(sch.chunks_mut(pw)).enumerate()
                    {
                        render_row(ci * rows_per + k, drow, srow);
                    }
                });
            }
        });
        if let Some(edge) = cam.flying_edge_m {
            flying_pixels(&mut img, edge, cam.flying_p, seed, frame_index);
        }
        img
    }

    /// Deprojects the valid pixels of `img` and pushes them, in the world frame given by the
    /// believed camera pose `pose_c_meas`, into `frame` (after `frame.begin`). Returns the
    /// number of points refused by the frame's bounds. ([`deproject_image`] with this camera's
    /// intrinsics.)
    pub fn deproject_into(
        &self,
        img: &DepthImage,
        pose_c_meas: &Isometry3<f64>,
        frame: &mut Frame,
    ) -> u32 {
        deproject_image(&self.intrinsics(), img, pose_c_meas, frame)
    }

    /// What [`deproject_image`] needs of this camera.
    pub fn intrinsics(&self) -> DepthIntrinsics {
        DepthIntrinsics {
            fx: self.model.fx,
            fy: self.model.fy,
            cx: self.model.cx,
            cy: self.model.cy,
            decimation: self.model.decimation,
        }
    }
}

/// The intrinsics of the full-resolution image that a decimated [`DepthImage`] is deprojected
/// with (the simulated camera's model; a compact golden-trace frame stores them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthIntrinsics {
    /// Focal lengths and principal point at full resolution [px].
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Decimation factor of the image.
    pub decimation: u32,
}

/// The host's reconstruction of a frame from its decimated depth image: every valid pixel that
/// is not a flying pixel ([`is_flying`]), in row order, deprojected through the centre of its
/// decimation block and transformed to the world by the believed camera pose `pose_c_meas`, is
/// pushed into `frame` (after `frame.begin`) with its stem flag. Returns the number of points
/// refused by the frame's bounds. Deterministic: the same image, intrinsics and pose give the
/// same frame, bit for bit (the golden traces' compact frames rely on it).
pub fn deproject_image(
    k: &DepthIntrinsics,
    img: &DepthImage,
    pose_c_meas: &Isometry3<f64>,
    frame: &mut Frame,
) -> u32 {
    let d = k.decimation as f64;
    let mut refused = 0u32;
    for v in 0..img.real_height {
        for u in 0..img.real_width {
            let i = v * img.width + u;
            let z = img.depth[i] as f64;
            if z <= 0.0 || is_flying(img, u, v) {
                continue;
            }
            let x = u as f64 * d + 0.5 * (d - 1.0);
            let y = v as f64 * d + 0.5 * (d - 1.0);
            let p_c = Vec3::new((x - k.cx) / k.fx * z, (y - k.cy) / k.fy * z, z);
            let p_w = pose_c_meas.transform_point(&p_c.into()).coords;
            if let Err(e) = frame.push(p_w, img.stem[i]) {
                if matches!(
                    e.why,
                    precut_core::cloud::PushError::FrameFull
                        | precut_core::cloud::PushError::StemFull
                ) {
                    refused += 1;
                }
            }
        }
    }
    refused
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Translation3, UnitQuaternion};

    fn cam() -> scene::Camera {
        scene::Camera {
            width: 848,
            height: 480,
            fx: 666.0,
            fy: 666.0,
            cx: 424.0,
            cy: 240.0,
            decimation: 3,
            near: 0.16,
            far: 3.0,
            noise_z2: 0.0,
            dropout: 0.0,
            flying_edge_m: None,
            flying_p: 0.0,
            fps: 30.0,
            latency_s: 0.0,
        }
    }

    #[test]
    fn hand_eye_error_moves_the_true_camera_in_the_believed_frame() {
        assert!(hand_eye_error(&[0.0; 3], &[0.0; 3]).is_none());
        let believed = pose();
        let d = hand_eye_error(&[0.01, 0.0, 0.0], &[0.0, 0.0, 0.02]).unwrap();
        let truth = believed * d;
        // 1 cm along the believed x_c (= −y of the world here), 0.02 rad about z_c.
        let dp = truth.translation.vector - believed.translation.vector;
        assert!((dp - Vec3::new(0.0, -0.01, 0.0)).norm() < 1e-15);
        assert!((truth.rotation.angle_to(&believed.rotation) - 0.02).abs() < 1e-12);
        let z_t = truth.rotation * Vec3::z();
        assert!(
            (z_t - Vec3::x()).norm() < 1e-12,
            "a turn about z_c keeps the view axis"
        );
        // A ball 1 m ahead seen by the true camera, deprojected with the believed pose: its
        // points land 1 cm the other way (the camera moved by −1 cm in y, the ball seems to
        // have moved by +1 cm); without the error they land on the ball.
        let geo = Geometry::new(&[Solid::Ball {
            c: Vec3::new(1.0, 0.0, 0.0),
            r: 0.05,
            kind: Kind::Bunch,
        }]);
        let cam = DepthCamera::new(&cam());
        let mean_y = |pose_true: &Isometry3<f64>| {
            let img = cam.render(&geo, pose_true, 1, 0, false);
            let mut f = Box::new(Frame::new());
            f.begin(0.0, believed.translation.vector, Vec3::zeros(), 0.7)
                .unwrap();
            cam.deproject_into(&img, &believed, &mut f);
            assert!(f.rest().len() > 50);
            f.rest().iter().map(|p| p.y).sum::<f64>() / f.rest().len() as f64
        };
        assert!(mean_y(&believed).abs() < 1e-3);
        let y = mean_y(&truth);
        assert!(
            (y - 0.01).abs() < 1e-3,
            "shifted opposite to the camera: {y}"
        );
    }

    #[test]
    fn frame_loss_rate_is_seeded_and_zero_is_none() {
        assert!(FrameLoss::new(0.0, 1).is_none());
        let count = |seed| {
            let mut l = FrameLoss::new(0.3, seed).unwrap();
            (0..10_000).filter(|_| l.lost()).count()
        };
        assert_eq!(count(4), count(4));
        assert_ne!(count(4), count(5));
        assert!((count(4) as f64 / 10_000.0 - 0.3).abs() < 0.02);
    }

    /// Camera at the origin looking along +x (z_c = x, x_c = −y, y_c = −z).
    fn pose() -> Isometry3<f64> {
        let r = Rotation3::from_basis_unchecked(&[-Vec3::y(), -Vec3::z(), Vec3::x()]);
        Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    #[test]
    fn decimated_size_is_padded_like_librealsense() {
        let c = DepthCamera::new(&cam());
        assert_eq!(c.decimated_size(), ((282, 160), (284, 160)));
        assert_eq!(284 * 160, precut_core::cloud::FRAME_CAP);
    }

    #[test]
    fn a_wall_gives_exact_depths_and_world_points_on_it() {
        let geo = Geometry::new(&[Solid::Cuboid {
            pose: Isometry3::translation(1.0, 0.0, 0.0),
            half: Vec3::new(0.01, 5.0, 5.0),
            kind: Kind::Box,
        }]);
        let c = DepthCamera::new(&cam());
        let img = c.render(&geo, &pose(), 1, 0, false);
        // Front face at x = 0.99: z = 0.99 for every real pixel, padding invalid.
        for v in 0..img.height {
            for u in 0..img.width {
                let z = img.depth[v * img.width + u];
                if u < 282 {
                    assert!((z - 0.99).abs() < 1e-6, "({u},{v}) {z}");
                } else {
                    assert_eq!(z, 0.0);
                }
            }
        }
        let mut f = Box::new(Frame::new());
        f.begin(0.0, Vec3::zeros(), Vec3::zeros(), 0.7).unwrap();
        assert_eq!(c.deproject_into(&img, &pose(), &mut f), 0);
        assert_eq!(f.len(), 282 * 160);
        assert!(f.rest().iter().all(|p| (p.x - 0.99).abs() < 1e-6));
        // Same image from one thread or two; full-res decimation agrees on a flat wall.
        let mut c1 = c.clone();
        c1.threads = 1;
        assert_eq!(c1.render(&geo, &pose(), 1, 0, false).depth, img.depth);
        let full = c.render(&geo, &pose(), 1, 0, true);
        assert!(full
            .depth
            .iter()
            .zip(&img.depth)
            .all(|(a, b)| (a - b).abs() < 1e-6));
    }

    #[test]
    fn stem_flag_comes_from_the_hit_solid_and_occluders_hide_it() {
        let stem = Solid::Capsule {
            a: Vec3::new(0.4, 0.0, 0.03),
            b: Vec3::new(0.4, 0.0, -0.03),
            r: 0.003,
            kind: Kind::Stem,
        };
        let c = DepthCamera::new(&cam());
        let img = c.render(
            &Geometry::new(std::slice::from_ref(&stem)),
            &pose(),
            1,
            0,
            false,
        );
        let n = img.stem_pixels();
        // 6 mm × 60 mm at 0.4 m with f = 222 px: ≈ 3.3 × 33 px.
        assert!((60..200).contains(&n), "{n}");
        let leaf = Solid::Disk {
            c: Vec3::new(0.3, 0.0, 0.0),
            n: Vec3::x(),
            r: 0.05,
            kind: Kind::Leaf,
        };
        let hidden = c.render(&Geometry::new(&[stem, leaf]), &pose(), 1, 0, false);
        assert_eq!(hidden.stem_pixels(), 0);
    }

    #[test]
    fn noise_grows_with_z_squared_and_is_seeded() {
        let mut m = cam();
        m.noise_z2 = 0.002;
        m.dropout = 0.1;
        let c = DepthCamera::new(&m);
        let sd = |x: f64| {
            let geo = Geometry::new(&[Solid::Cuboid {
                pose: Isometry3::translation(x + 0.01, 0.0, 0.0),
                half: Vec3::new(0.01, 5.0, 5.0),
                kind: Kind::Box,
            }]);
            let img = c.render(&geo, &pose(), 9, 4, false);
            let v: Vec<f64> = img
                .depth
                .iter()
                .filter(|z| **z > 0.0)
                .map(|z| *z as f64 - x)
                .collect();
            let drop = 1.0 - v.len() as f64 / (282.0 * 160.0);
            assert!((drop - 0.1).abs() < 0.01, "dropout {drop}");
            let s = (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
            (s, img.depth)
        };
        let (s1, a) = sd(0.5);
        let (s2, _) = sd(1.0);
        assert!((s1 / (0.002 * 0.25) - 1.0).abs() < 0.05, "{s1}");
        assert!((s2 / s1 - 4.0).abs() < 0.3, "{s2} / {s1}");
        assert_eq!(sd(0.5).1, a);
    }

    #[test]
    fn near_and_far_limits_invalidate() {
        let c = DepthCamera::new(&cam());
        for x in [0.1, 3.5] {
            let geo = Geometry::new(&[Solid::Ball {
                c: Vec3::new(x + 0.05, 0.0, 0.0),
                r: 0.05,
                kind: Kind::Bunch,
            }]);
            let img = c.render(&geo, &pose(), 1, 0, false);
            assert!(img.depth.iter().all(|z| *z == 0.0), "x = {x}");
        }
    }
}
