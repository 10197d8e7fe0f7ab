//! Compact frames (format version 3): a frame stored as what the host built it from — the
//! decimated depth image, the intrinsics, the believed camera pose and the stem labels — when
//! the host's deterministic reconstruction ([`deproject_image`]) gives the core's input back
//! bit for bit. The recorder checks that when it writes the frame ([`DepthFrame::reproduces`]);
//! the reader rebuilds the points and checks them against the digest stored with them.
//!
//! # Layout of a compact frame's image (after the frame's common fields, see [`crate::golden`])
//!
//! | size | field |
//! | --- | --- |
//! | 1 | reconstruction (1: [`deproject_image`] of a decimated `f32` depth image) |
//! | 8 | digest of the core's input ([`digest`]: FNV-1a 64 of the counts and the points' bits) |
//! | 2 + 2 | width, height of the image's real area [px] (`u16`, product ≤ [`PIXELS_CAP`]) |
//! | 32 | fx, fy, cx, cy at full resolution [px] (`f64`) |
//! | 1 | decimation factor (1 … 8) |
//! | 56 | the believed camera pose: translation (3 × `f64`) [m], unit quaternion (i, j, k, w) |
//! | ⌈w·h/8⌉ | validity bits, row-major, least significant bit first (a pixel is valid when its depth's bits are not 0) |
//! | ⌈n/8⌉ | stem bits of the n valid pixels, in the same order |
//! | 4 × n | the valid depths: byte plane k (k = 0 … 3) of each residual `zigzag(bits − pred)` |
//!
//! `bits` is the `f32`'s IEEE-754 pattern; `pred` is the mean of the bits of the left and the
//! upper neighbour where both are valid, else the one that is, else the previous valid pixel's
//! (0 for the first). Positive depths order like their bits, so the residuals of a smooth
//! surface are small and their high planes compress to almost nothing in the chunk's zlib.
//! Decoding is bounded by the image size and never panics.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use precut_core::cloud::{Dropped, Frame};
use precut_core::Vec3;

use super::format::FrameView;
use crate::sim::camera::{deproject_image, DepthImage, DepthIntrinsics};
use crate::sim::runner::DepthSource;

/// The only reconstruction this build knows: [`deproject_image`].
pub const RECON_DEPROJECT: u8 = 1;
/// Most pixels of a stored image: 848 × 480 = 407,040 undecimated, rounded up to 2^20.
pub const PIXELS_CAP: usize = 1 << 20;
/// Largest decimation factor (the simulator's scene rule).
pub const DECIMATION_CAP: u32 = 8;
/// Bytes of a compact frame's fixed part: reconstruction, digest, size, intrinsics,
/// decimation, pose.
pub const FIXED_LEN: usize = 1 + 8 + 4 + 32 + 1 + 56;

/// A decimated depth image with what it was deprojected with.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthFrame {
    pub intrinsics: DepthIntrinsics,
    /// Real (unpadded) size [px].
    pub width: usize,
    pub height: usize,
    /// The believed camera pose ({C} in {0}): translation [m] and unit quaternion (i, j, k, w),
    /// exactly as the host's isometry holds them.
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
    /// Depth [m] (bits 0: invalid) and stem flag of each pixel, row-major.
    pub depth: Vec<f32>,
    pub stem: Vec<bool>,
}

impl DepthFrame {
    /// An image of no pixels with these intrinsics, at the identity pose: a buffer that
    /// [`DepthFrame::copy_from`] fills.
    pub fn empty(intrinsics: DepthIntrinsics) -> DepthFrame {
        DepthFrame {
            intrinsics,
            width: 0,
            height: 0,
            translation: [0.0; 3],
            rotation: [0.0; 4],
            depth: Vec::new(),
            stem: Vec::new(),
        }
    }

    /// The real area of the source image, its intrinsics and pose.
    pub fn of(src: &DepthSource<'_>) -> DepthFrame {
        let mut d = DepthFrame::empty(src.intrinsics);
        d.copy_from(src);
        d
    }

    /// As [`DepthFrame::of`], into this frame's buffers (no allocation once they are large
    /// enough).
    pub fn copy_from(&mut self, src: &DepthSource<'_>) {
        let img = src.image;
        let (w, h) = (img.real_width, img.real_height);
        self.depth.clear();
        self.stem.clear();
        for v in 0..h {
            let row = v * img.width;
            self.depth.extend_from_slice(&img.depth[row..row + w]);
            self.stem.extend_from_slice(&img.stem[row..row + w]);
        }
        let t = src.pose_c.translation.vector;
        let q = src.pose_c.rotation.coords;
        self.intrinsics = src.intrinsics;
        self.width = w;
        self.height = h;
        self.translation = [t.x, t.y, t.z];
        self.rotation = [q[0], q[1], q[2], q[3]];
    }

    /// The believed pose, with the stored quaternion taken as it is (not renormalised).
    pub fn pose(&self) -> Isometry3<f64> {
        let [x, y, z] = self.translation;
        let [i, j, k, w] = self.rotation;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::new_unchecked(Quaternion::new(w, i, j, k)),
        )
    }

    /// The image as the reconstruction reads it (no padding: the padding is never read).
    pub fn image(&self) -> DepthImage {
        DepthImage {
            width: self.width,
            height: self.height,
            real_width: self.width,
            real_height: self.height,
            depth: self.depth.clone(),
            stem: self.stem.clone(),
        }
    }

    /// Rebuilds the core's frame into `f`: `begin` with the recorded header, then the host's
    /// reconstruction. `Err`: the header is refused.
    pub fn rebuild(
        &self,
        t_capture: f64,
        p_c: Vec3,
        p_g: Vec3,
        stem_range: f64,
        f: &mut Frame,
    ) -> Result<(), String> {
        f.begin(t_capture, p_c, p_g, stem_range)
            .map_err(|e| format!("frame header: {e}"))?;
        deproject_image(&self.intrinsics, &self.image(), &self.pose(), f);
        Ok(())
    }

    /// Whether rebuilding from this image gives `frame` bit for bit (points, flags, order and
    /// drop counters); `scratch` is overwritten. The recorder's check before it stores a frame
    /// compactly.
    pub fn reproduces(&self, frame: &Frame, scratch: &mut Frame) -> bool {
        self.reproduces_points(&FrameView::of(frame), scratch)
    }

    /// As [`DepthFrame::reproduces`], of a frame's recorded fields (`f.depth` is ignored).
    pub fn reproduces_points(&self, f: &FrameView<'_>, scratch: &mut Frame) -> bool {
        self.rebuild(f.t_capture, f.p_c, f.p_g, f.stem_range, scratch)
            .is_ok()
            && scratch.dropped() == f.dropped
            && bits_eq(scratch.stem(), f.stem)
            && bits_eq(scratch.rest(), f.rest)
    }

    /// Appends the image part of the layout above (`digest`: of the frame it reproduces).
    pub fn encode(&self, digest: u64, b: &mut Vec<u8>) {
        let k = &self.intrinsics;
        b.push(RECON_DEPROJECT);
        b.extend_from_slice(&digest.to_le_bytes());
        b.extend_from_slice(&(self.width as u16).to_le_bytes());
        b.extend_from_slice(&(self.height as u16).to_le_bytes());
        for x in [k.fx, k.fy, k.cx, k.cy] {
            b.extend_from_slice(&x.to_bits().to_le_bytes());
        }
        b.push(k.decimation as u8);
        for x in self.translation.iter().chain(&self.rotation) {
            b.extend_from_slice(&x.to_bits().to_le_bytes());
        }
        let n_px = self.width * self.height;
        let bits: Vec<u32> = self.depth.iter().map(|z| z.to_bits()).collect();
        let start = b.len();
        b.resize(start + n_px.div_ceil(8), 0);
        let mut n = 0usize;
        for (i, x) in bits.iter().enumerate() {
            if *x != 0 {
                b[start + i / 8] |= 1 << (i % 8);
                n += 1;
            }
        }
        let start = b.len();
        b.resize(start + n.div_ceil(8), 0);
        let mut j = 0;
        for (x, s) in bits.iter().zip(&self.stem) {
            if *x != 0 {
                if *s {
                    b[start + j / 8] |= 1 << (j % 8);
                }
                j += 1;
            }
        }
        let start = b.len();
        b.resize(start + 4 * n, 0);
        let mut j = 0;
        let mut prev = 0u32;
        for i in 0..n_px {
            let x = bits[i];
            if x == 0 {
                continue;
            }
            let r = x.wrapping_sub(predict(&bits, self.width, i, prev));
            let zz = zigzag(r);
            for (p, byte) in zz.to_le_bytes().iter().enumerate() {
                b[start + p * n + j] = *byte;
            }
            prev = x;
            j += 1;
        }
    }
}

/// Zigzag: a residual read as `i32`, small magnitudes to small codes.
fn zigzag(r: u32) -> u32 {
    let r = r as i32;
    ((r << 1) ^ (r >> 31)) as u32
}

/// Zigzag back: the residual whose encoding is `zz`.
fn unzigzag(zz: u32) -> u32 {
    (zz >> 1) ^ 0u32.wrapping_sub(zz & 1)
}

/// The predictor of pixel `i` (see the module documentation); `bits` of the pixels before `i`
/// are final.
fn predict(bits: &[u32], w: usize, i: usize, prev: u32) -> u32 {
    let left = (!i.is_multiple_of(w))
        .then(|| bits[i - 1])
        .filter(|x| *x != 0);
    let up = (i >= w).then(|| bits[i - w]).filter(|x| *x != 0);
    match (left, up) {
        (Some(a), Some(b)) => ((u64::from(a) + u64::from(b)) / 2) as u32,
        (Some(a), None) => a,
        (None, Some(b)) => b,
        (None, None) => prev,
    }
}

/// The fixed part of a compact frame, read before its variable part.
#[derive(Clone, Copy, Debug)]
pub struct Fixed {
    pub digest: u64,
    pub width: usize,
    pub height: usize,
    pub intrinsics: DepthIntrinsics,
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

impl Fixed {
    /// Parses [`FIXED_LEN`] bytes; `Err` names the field at fault.
    pub fn parse(b: &[u8; FIXED_LEN]) -> Result<Fixed, String> {
        if b[0] != RECON_DEPROJECT {
            return Err(format!(
                "unknown reconstruction {} (this build knows {RECON_DEPROJECT})",
                b[0]
            ));
        }
        let u64_at = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[i..i + 8]);
            u64::from_le_bytes(a)
        };
        let f64_at = |i: usize| f64::from_bits(u64_at(i));
        let width = usize::from(u16::from_le_bytes([b[9], b[10]]));
        let height = usize::from(u16::from_le_bytes([b[11], b[12]]));
        if width == 0 || height == 0 || width * height > PIXELS_CAP {
            return Err(format!(
                "image of {width} × {height} px (1 to {PIXELS_CAP} pixels)"
            ));
        }
        let decimation = u32::from(b[45]);
        if !(1..=DECIMATION_CAP).contains(&decimation) {
            return Err(format!("decimation {decimation} (1 to {DECIMATION_CAP})"));
        }
        let intrinsics = DepthIntrinsics {
            fx: f64_at(13),
            fy: f64_at(21),
            cx: f64_at(29),
            cy: f64_at(37),
            decimation,
        };
        let t = [f64_at(46), f64_at(54), f64_at(62)];
        let q = [f64_at(70), f64_at(78), f64_at(86), f64_at(94)];
        if t.iter().chain(&q).any(|x| !x.is_finite())
            || [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy]
                .iter()
                .any(|x| !x.is_finite())
        {
            return Err("non-finite intrinsics or camera pose".into());
        }
        Ok(Fixed {
            digest: u64_at(1),
            width,
            height,
            intrinsics,
            translation: t,
            rotation: q,
        })
    }

    /// Bytes of the validity bits.
    pub fn mask_len(&self) -> usize {
        (self.width * self.height).div_ceil(8)
    }

    /// Decodes the variable part: `mask` (validity bits), then `rest` = stem bits and planes
    /// of the `n` valid pixels (`n` = the mask's ones; `rest` must be `n.div_ceil(8) + 4n`
    /// bytes, see [`valid_pixels`]).
    pub fn decode(&self, mask: &[u8], rest: &[u8]) -> Result<DepthFrame, String> {
        let n_px = self.width * self.height;
        if mask.len() != self.mask_len() {
            return Err(format!(
                "{} bytes of validity bits for {n_px} pixels",
                mask.len()
            ));
        }
        let n = valid_pixels(mask, n_px);
        if rest.len() != n.div_ceil(8) + 4 * n {
            return Err(format!(
                "{} bytes of labels and depths for {n} valid pixels",
                rest.len()
            ));
        }
        let (stem_bits, planes) = rest.split_at(n.div_ceil(8));
        let mut bits = vec![0u32; n_px];
        let mut stem = vec![false; n_px];
        let mut j = 0;
        let mut prev = 0u32;
        for i in 0..n_px {
            if mask[i / 8] & (1 << (i % 8)) == 0 {
                continue;
            }
            let zz = u32::from_le_bytes([
                planes[j],
                planes[n + j],
                planes[2 * n + j],
                planes[3 * n + j],
            ]);
            let x = predict(&bits, self.width, i, prev).wrapping_add(unzigzag(zz));
            if x == 0 {
                return Err(format!("pixel {i}: a valid pixel decodes to depth bits 0"));
            }
            bits[i] = x;
            stem[i] = stem_bits[j / 8] & (1 << (j % 8)) != 0;
            prev = x;
            j += 1;
        }
        Ok(DepthFrame {
            intrinsics: self.intrinsics,
            width: self.width,
            height: self.height,
            translation: self.translation,
            rotation: self.rotation,
            depth: bits.into_iter().map(f32::from_bits).collect(),
            stem,
        })
    }
}

/// The valid pixels that the first `n_px` bits of `mask` name (bits past `n_px` are ignored).
pub fn valid_pixels(mask: &[u8], n_px: usize) -> usize {
    (0..n_px.min(mask.len() * 8))
        .filter(|i| mask[i / 8] & (1 << (i % 8)) != 0)
        .count()
}

fn bits_eq(a: &[Vec3], b: &[Vec3]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(p, q)| {
            p.x.to_bits() == q.x.to_bits()
                && p.y.to_bits() == q.y.to_bits()
                && p.z.to_bits() == q.z.to_bits()
        })
}

/// FNV-1a (64 bit) of a frame's counts, drop counters and every coordinate's bits in push
/// order (stem points, then the rest): the check that a rebuilt frame is the recorded one.
pub fn digest(stem: &[Vec3], rest: &[Vec3], d: Dropped) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(PRIME);
        }
    };
    eat(stem.len() as u64);
    eat(rest.len() as u64);
    for c in [d.non_finite, d.stem_out_of_range, d.frame_full, d.stem_full] {
        eat(u64::from(c));
    }
    for p in stem.iter().chain(rest) {
        eat(p.x.to_bits());
        eat(p.y.to_bits());
        eat(p.z.to_bits());
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> DepthFrame {
        let (w, h) = (13, 7);
        let mut depth = vec![0.0f32; w * h];
        let mut stem = vec![false; w * h];
        for (i, z) in depth.iter_mut().enumerate() {
            if i % 5 != 3 {
                *z = 0.3 + 0.001 * (i % w) as f32 + 1e-5 * ((i * 7919) % 13) as f32;
            }
            stem[i] = i % 3 == 0;
        }
        depth[20] = f32::from_bits(1); // the smallest subnormal
        depth[21] = f32::NAN;
        depth[22] = -0.5;
        DepthFrame {
            intrinsics: DepthIntrinsics {
                fx: 665.0,
                fy: 665.0,
                cx: 424.0,
                cy: 240.0,
                decimation: 3,
            },
            width: w,
            height: h,
            translation: [0.1, -0.2, 0.3],
            rotation: [0.0, 0.6, 0.0, 0.8],
            depth,
            stem,
        }
    }

    fn decode_all(b: &[u8]) -> Result<DepthFrame, String> {
        let fixed: &[u8; FIXED_LEN] = b[..FIXED_LEN].try_into().unwrap();
        let f = Fixed::parse(fixed)?;
        let (mask, rest) = b[FIXED_LEN..].split_at(f.mask_len());
        f.decode(mask, rest)
    }

    #[test]
    fn images_round_trip_bit_for_bit() {
        let d = sample();
        let mut b = Vec::new();
        d.encode(42, &mut b);
        let back = decode_all(&b).unwrap();
        let bits = |d: &DepthFrame| d.depth.iter().map(|z| z.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&d));
        // Labels of invalid pixels are not stored (they are never read).
        for (i, z) in d.depth.iter().enumerate() {
            if z.to_bits() != 0 {
                assert_eq!(back.stem[i], d.stem[i], "{i}");
            } else {
                assert!(!back.stem[i]);
            }
        }
        assert_eq!(back.rotation, d.rotation);
        assert_eq!(back.intrinsics, d.intrinsics);
        for k in 0..=u32::MAX.count_ones() {
            let r = 1u32.wrapping_shl(k).wrapping_sub(1);
            let zz = zigzag(r);
            assert_eq!(unzigzag(zz), r);
        }
    }

    #[test]
    fn bad_images_are_named_errors() {
        let d = sample();
        let mut b = Vec::new();
        d.encode(0, &mut b);
        let mut v = b.clone();
        v[0] = 9;
        assert!(decode_all(&v).unwrap_err().contains("reconstruction 9"));
        let mut v = b.clone();
        v[45] = 0;
        assert!(decode_all(&v).unwrap_err().contains("decimation 0"));
        let mut v = b.clone();
        v[9..13].copy_from_slice(&[0xff, 0xff, 0xff, 0xff]);
        assert!(decode_all(&v).unwrap_err().contains("pixels"));
        let e = decode_all(&b[..b.len() - 1]).unwrap_err();
        assert!(e.contains("valid pixels"), "{e}");
    }

    /// Seeded byte mutations of an encoded image (flips, overwrites, forged sizes, cuts,
    /// duplicated and deleted spans) through parse, decode and rebuild: never a panic.
    #[test]
    fn mutated_images_never_panic() {
        let d = sample();
        let mut base = Vec::new();
        d.encode(0, &mut base);
        let mut rng = crate::camera::testutil::XorShift(0x00c0_ffee_0016);
        let mut frame = Box::new(Frame::new());
        let (mut decoded, mut refused) = (0, 0);
        for _ in 0..20_000 {
            let mut b = base.clone();
            crate::camera::testutil::mutate(&mut rng, &mut b);
            let Some((fixed, rest)) = b.split_first_chunk::<FIXED_LEN>() else {
                refused += 1;
                continue;
            };
            let got = Fixed::parse(fixed).and_then(|f| {
                let (mask, rest) = rest.split_at(f.mask_len().min(rest.len()));
                f.decode(mask, rest)
            });
            match got {
                Ok(img) => {
                    decoded += 1;
                    let _ = img.rebuild(0.0, Vec3::zeros(), Vec3::zeros(), 0.7, &mut frame);
                }
                Err(e) => {
                    assert!(!e.is_empty());
                    refused += 1;
                }
            }
        }
        assert!(
            decoded > 1000 && refused > 1000,
            "{decoded} decoded, {refused} refused"
        );
    }

    /// The reconstruction of a rendered scene reproduces the frame that the simulator built.
    #[test]
    fn a_rendered_frame_is_reproduced_and_a_changed_one_is_not() {
        use crate::sim::camera::{DepthCamera, Geometry};
        use crate::sim::crop::{Crop, WindField};
        use precut_core::kinematics::ArmKinematics;
        let scene = crate::sim::scene::Scene::load("mockup-vine").unwrap();
        for hw in [
            crate::sim::scene::Hardware::Ideal,
            crate::sim::scene::Hardware::Ur5eD415,
        ] {
            let scene = scene.with_hardware(hw);
            let kin_c = ArmKinematics::new(&scene.arms.camera);
            let kin_g = ArmKinematics::new(&scene.arms.grasp);
            let crop = Crop::new(&scene.stem, &scene.bunch);
            let wind = WindField::new(scene.wind.as_ref(), scene.leaves.len(), scene.seed);
            let geo = Geometry::new(&crate::sim::runner::solids(
                &scene,
                &crop,
                &wind,
                &kin_g,
                &scene.q0_grasp,
                0.0,
            ));
            let cam = DepthCamera::new(&scene.camera);
            let pose = kin_c.fk(&scene.q0_camera);
            let img = cam.render(&geo, &pose, scene.seed, 3, false);
            let mut f = Box::new(Frame::new());
            f.begin(0.1, pose.translation.vector, Vec3::zeros(), 0.7)
                .unwrap();
            cam.deproject_into(&img, &pose, &mut f);
            assert!(f.rest().len() > 1000);
            let src = DepthSource {
                image: &img,
                intrinsics: cam.intrinsics(),
                pose_c: &pose,
            };
            let d = DepthFrame::of(&src);
            let mut scratch = Box::new(Frame::new());
            assert!(d.reproduces(&f, &mut scratch), "{hw:?}");
            let mut b = Vec::new();
            d.encode(digest(f.stem(), f.rest(), f.dropped()), &mut b);
            let back = decode_all(&b).unwrap();
            assert!(back.reproduces(&f, &mut scratch), "{hw:?}");
            let mut other = d.clone();
            other.intrinsics.fx += 1e-9;
            assert!(!other.reproduces(&f, &mut scratch));
        }
    }
}
