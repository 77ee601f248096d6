//! The pixel observation: a small rendering of the planar arm and its target, drawn in
//! software from the arm's own state (no GPU, no camera model).
//!
//! Where it sits: with `ArmConfig::pixels = S` the arm observes `S x S x 3` values instead
//! of its state vector ([`crate::arm`]), like a colour camera whose three channels are:
//! 0 the arm this step, 1 the arm the step before (the same after a reset), so motion is
//! visible (frame stacking, as in the Atari recipe), and 2 the target. The target has its
//! own channel because in one grey image the hand covers it exactly when precision matters.
//! A convolutional policy ([`crate::conv`]) reads it.
//!
//! The image (normative for the observation, which the policy's first layer sees):
//! row-major, row 0 at the top. The base sits at the image centre; the world point `(x, y)`
//! maps to pixel coordinates `(col, row) = (S/2 + x * ppm, S/2 - y * ppm)` with `ppm =
//! (S/2 - 2.5) / reach`, so a stretched arm's drawn edge stays inside the border, and pixel
//! `(r, c)` is sampled at its centre `(c + 0.5, r + 0.5)`. Each link is a capsule from its
//! joint to the next: a pixel at distance `d` (pixels) from the segment gets `clamp(1.5 -
//! d, 0, 1)` (fully lit within half a pixel, fading to 0 at 1.5), the maximum over the
//! links. The target is a disc of radius `rt = max(target_radius * ppm, 1.5)`: `clamp(rt +
//! 0.5 - d, 0, 1)`. The soft edges carry sub-pixel positions, which a success radius near
//! one pixel needs.

use super::config::{ArmConfig, NUM_JOINTS};
use super::task::Point;

/// Pixels per metre for an image of side `size`.
fn pixels_per_metre(cfg: &ArmConfig, size: usize) -> f32 {
    (size as f32 * 0.5 - 2.5) / cfg.reach()
}

/// The joint positions of the planar arm, base first, end effector last.
fn joint_points(cfg: &ArmConfig, q: &[f32; NUM_JOINTS]) -> [[f32; 2]; NUM_JOINTS + 1] {
    let mut pts = [[0.0; 2]; NUM_JOINTS + 1];
    let mut phi = 0.0_f32;
    for i in 0..NUM_JOINTS {
        phi += q[i];
        pts[i + 1] = [
            pts[i][0] + cfg.link_lengths[i] * phi.cos(),
            pts[i][1] + cfg.link_lengths[i] * phi.sin(),
        ];
    }
    pts
}

/// Distance from `p` to the segment `a`-`b`.
fn segment_distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let (ab, ap) = ([b[0] - a[0], b[1] - a[1]], [p[0] - a[0], p[1] - a[1]]);
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (dx, dy) = (ap[0] - t * ab[0], ap[1] - t * ab[1]);
    (dx * dx + dy * dy).sqrt()
}

/// Applies `shade(distance-independent pixel centre)` to every pixel of the square box
/// `[lo, hi]` (pixel coordinates, clipped to the image), keeping the maximum.
fn paint(
    img: &mut [f32],
    size: usize,
    lo: [f32; 2],
    hi: [f32; 2],
    shade: impl Fn([f32; 2]) -> f32,
) {
    let clip = |v: f32| (v.max(0.0) as usize).min(size);
    let (c0, c1) = (clip(lo[0].floor()), clip(hi[0].ceil() + 1.0));
    let (r0, r1) = (clip(lo[1].floor()), clip(hi[1].ceil() + 1.0));
    for r in r0..r1 {
        let row = &mut img[r * size..(r + 1) * size];
        for (c, px) in row.iter_mut().enumerate().take(c1).skip(c0) {
            let v = shade([c as f32 + 0.5, r as f32 + 0.5]);
            if v > *px {
                *px = v;
            }
        }
    }
}

/// Renders the target into `img` (`size * size` values, overwritten), as the module docs
/// define. It stays put for an episode, so the arm renders it once a reset.
pub fn render_target(cfg: &ArmConfig, target: Point, size: usize, img: &mut [f32]) {
    let img = &mut img[..size * size];
    img.fill(0.0);
    let (ppm, to_px) = frame(cfg, size);
    let rt = (cfg.target_radius * ppm).max(1.5);
    let t = to_px([target[0], target[1]]);
    let (lo, hi) = (
        [t[0] - rt - 1.0, t[1] - rt - 1.0],
        [t[0] + rt + 1.0, t[1] + rt + 1.0],
    );
    paint(img, size, lo, hi, |p| {
        let d = ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2)).sqrt();
        (rt + 0.5 - d).clamp(0.0, 1.0)
    });
}

/// Renders the arm at joint angles `q` into `img` (`size * size` values, overwritten), as
/// the module docs define.
pub fn render_arm(cfg: &ArmConfig, q: &[f32; NUM_JOINTS], size: usize, img: &mut [f32]) {
    let img = &mut img[..size * size];
    img.fill(0.0);
    let (_, to_px) = frame(cfg, size);
    let pts = joint_points(cfg, q).map(to_px);
    for seg in pts.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let lo = [a[0].min(b[0]) - 2.0, a[1].min(b[1]) - 2.0];
        let hi = [a[0].max(b[0]) + 2.0, a[1].max(b[1]) + 2.0];
        paint(img, size, lo, hi, |p| {
            (1.5 - segment_distance(p, a, b)).clamp(0.0, 1.0)
        });
    }
}

/// Pixels per metre and the world-to-pixel map for an image of side `size`.
fn frame(cfg: &ArmConfig, size: usize) -> (f32, impl Fn([f32; 2]) -> [f32; 2]) {
    let ppm = pixels_per_metre(cfg, size);
    let half = size as f32 * 0.5;
    (ppm, move |p: [f32; 2]| {
        [half + p[0] * ppm, half - p[1] * ppm]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(img: &[f32], size: usize, x: f32, y: f32, cfg: &ArmConfig) -> f32 {
        let ppm = pixels_per_metre(cfg, size);
        let half = size as f32 * 0.5;
        let (c, r) = ((half + x * ppm) as usize, (half - y * ppm) as usize);
        img[r * size + c]
    }

    fn draw(cfg: &ArmConfig, q: [f32; 3], target: Point, size: usize) -> (Vec<f32>, Vec<f32>) {
        let (mut arm, mut t) = (vec![0.7; size * size], vec![0.7; size * size]);
        render_arm(cfg, &q, size, &mut arm);
        render_target(cfg, target, size, &mut t);
        (arm, t)
    }

    #[test]
    fn a_stretched_arm_lights_its_links_and_the_target_its_own_channel() {
        let cfg = ArmConfig::default();
        let size = 64;
        let (arm, target) = draw(&cfg, [0.0; 3], [0.0, 0.6, 0.0], size);
        // Along +x from the base to the reach: lit. Above the base at 0.6 m: the target.
        for x in [0.05, 0.3, 0.5, 0.9, 0.98] {
            assert_eq!(at(&arm, size, x, 0.0, &cfg), 1.0, "link at x = {x}");
            assert_eq!(at(&target, size, x, 0.0, &cfg), 0.0, "no target at x = {x}");
        }
        assert_eq!(at(&target, size, 0.0, 0.6, &cfg), 1.0);
        assert_eq!(at(&arm, size, 0.0, 0.6, &cfg), 0.0);
        // Far from both: dark. Every value in [0, 1].
        assert_eq!(at(&arm, size, -0.6, -0.6, &cfg), 0.0);
        assert!(arm.iter().chain(&target).all(|v| (0.0..=1.0).contains(v)));
        // The arm covers roughly its length times its ~2-pixel width.
        let lit: f32 = arm.iter().filter(|&&v| v == 1.0).count() as f32;
        let ppm = pixels_per_metre(&cfg, size);
        assert!((ppm * 1.5..ppm * 3.5).contains(&lit), "{lit} lit pixels");
    }

    /// The hand on the target hides neither: the reason the target has its own channel.
    #[test]
    fn the_hand_over_the_target_leaves_both_visible() {
        let cfg = ArmConfig::default();
        let (arm, target) = draw(&cfg, [0.0; 3], [1.0, 0.0, 0.0], 32);
        let tip = at(&arm, 32, 0.98, 0.0, &cfg);
        assert!(
            tip > 0.5 && at(&target, 32, 0.98, 0.0, &cfg) > 0.5,
            "tip {tip}"
        );
    }

    #[test]
    fn the_image_follows_the_joints_and_stays_inside() {
        let cfg = ArmConfig::default();
        let size = 32;
        let (a, _) = draw(&cfg, [0.0; 3], [0.5, 0.5, 0.0], size);
        let (b, _) = draw(&cfg, [1.0, 0.0, 0.0], [0.5, 0.5, 0.0], size);
        assert_ne!(a, b);
        assert!(at(&b, size, 1.0_f32.cos() * 0.7, 1.0_f32.sin() * 0.7, &cfg) > 0.5);
        // Straight up and fully stretched: the tip is lit, the border row is not.
        let (a, _) = draw(
            &cfg,
            [std::f32::consts::FRAC_PI_2, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            size,
        );
        assert!(
            a[..size].iter().all(|&v| v == 0.0),
            "top row must stay dark"
        );
        assert!(at(&a, size, 0.0, 0.97, &cfg) > 0.5);
    }

    #[test]
    fn rendering_is_a_pure_function_of_its_inputs() {
        let cfg = ArmConfig::default();
        let q = [0.3, -1.2, 2.0];
        assert_eq!(
            draw(&cfg, q, [-0.4, 0.2, 0.0], 64),
            draw(&cfg, q, [-0.4, 0.2, 0.0], 64)
        );
    }
}
