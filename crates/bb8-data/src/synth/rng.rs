//! A small, portable, seedable random number generator (PCG32, O'Neill 2014)
//! so that a synthetic data set is the same for a seed on every platform and
//! every version of the crate's dependencies.

use bb8_core::nalgebra::{Unit, Vector3};

/// PCG32 multiplier (O'Neill, "PCG: A Family of Simple Fast Space-Efficient
/// Statistically Good Algorithms for Random Number Generation", 2014).
const PCG_MULT: u64 = 6_364_136_223_846_793_005;

/// A PCG-XSH-RR 64/32 generator.
#[derive(Debug, Clone)]
pub struct Pcg32 {
    state: u64,
    inc: u64,
}

/// Largest [`Pcg32::byte_sum`]: four bytes of 255.
pub const NORMAL_FAST_MAX_SUM: u32 = 4 * 255;

impl Pcg32 {
    /// A generator for `seed` on stream `stream` (independent sequences for
    /// different streams, e.g. one per worker or per image index).
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut g = Self {
            state: 0,
            inc: (stream << 1) | 1,
        };
        g.next_u32();
        g.state = g.state.wrapping_add(seed);
        g.next_u32();
        g
    }

    /// The next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// A uniform f64 in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        let hi = u64::from(self.next_u32()) << 21;
        let lo = u64::from(self.next_u32() >> 11);
        ((hi | lo) as f64) * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform f64 in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// A uniform integer in [0, n) (n > 0; returns 0 for n == 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        // Multiply-shift reduction on 64 bits; the bias is below 2^-32 for the
        // sizes used here (image counts, pixel offsets).
        let r = (u64::from(self.next_u32()) << 32) | u64::from(self.next_u32());
        ((u128::from(r) * n as u128) >> 64) as usize
    }

    /// `true` with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.next_f64() < p
    }

    /// A standard normal sample (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.next_f64(); // (0, 1]
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }

    /// A fast approximately normal sample (the sum of four uniforms, scaled
    /// to unit variance; tails end at ±3.46). For per-pixel sensor noise,
    /// where [`Pcg32::normal`] would cost more than the rest of a frame.
    pub fn normal_fast(&mut self) -> f64 {
        Self::normal_fast_of_sum(Self::byte_sum(self.next_u32()))
    }

    /// The sum of the four bytes of `r` (0 to [`NORMAL_FAST_MAX_SUM`]), from which
    /// [`Pcg32::normal_fast`] makes its value.
    #[inline]
    pub fn byte_sum(r: u32) -> u32 {
        (r & 0xff) + ((r >> 8) & 0xff) + ((r >> 16) & 0xff) + (r >> 24)
    }

    /// The value [`Pcg32::normal_fast`] returns for a byte sum `s`.
    #[inline]
    pub fn normal_fast_of_sum(s: u32) -> f64 {
        // Four uniforms on 0..=255: mean 510, variance 4 · (256² − 1) / 12.
        const MEAN: f64 = 510.0;
        const INV_STD: f64 = 0.006_765_875_086_793_228; // 1 / sqrt(4 * 65535 / 12)
        (f64::from(s) - MEAN) * INV_STD
    }

    /// A unit vector uniform on the sphere.
    pub fn unit_vector(&mut self) -> Unit<Vector3<f64>> {
        let z = self.uniform(-1.0, 1.0);
        let phi = self.uniform(0.0, core::f64::consts::TAU);
        let r = (1.0 - z * z).max(0.0).sqrt();
        Unit::new_unchecked(Vector3::new(r * phi.cos(), r * phi.sin(), z))
    }

    /// A new generator derived from this one's next output, for a sub-task
    /// (e.g. one per sample) so that adding draws in one place does not shift
    /// every later sample.
    pub fn fork(&mut self, stream: u64) -> Self {
        let seed = (u64::from(self.next_u32()) << 32) | u64::from(self.next_u32());
        Self::new(seed, stream)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_for_a_seed() {
        let mut a = Pcg32::new(42, 7);
        let mut b = Pcg32::new(42, 7);
        for _ in 0..100 {
            assert_eq!(a.next_u32(), b.next_u32());
        }
        let mut c = Pcg32::new(43, 7);
        let same = (0..100).filter(|_| a.next_u32() == c.next_u32()).count();
        assert!(same < 3);
    }

    #[test]
    fn uniform_and_normal_moments() {
        let mut g = Pcg32::new(1, 1);
        let n = 200_000;
        let (mut s, mut s2, mut m) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let x = g.normal();
            s += x;
            s2 += x * x;
            m += g.next_f64();
        }
        let nf = f64::from(n);
        assert!((s / nf).abs() < 0.01);
        assert!((s2 / nf - 1.0).abs() < 0.02);
        assert!((m / nf - 0.5).abs() < 0.005);
    }

    #[test]
    fn fast_normal_has_unit_variance() {
        let mut g = Pcg32::new(4, 4);
        let n = 100_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let x = g.normal_fast();
            s += x;
            s2 += x * x;
        }
        assert!((s / f64::from(n)).abs() < 0.01);
        assert!((s2 / f64::from(n) - 1.0).abs() < 0.02);
    }

    #[test]
    fn below_stays_in_range_and_covers_it() {
        let mut g = Pcg32::new(3, 0);
        let mut seen = [0usize; 7];
        for _ in 0..7000 {
            seen[g.below(7)] += 1;
        }
        assert!(seen.iter().all(|&c| c > 800));
        assert_eq!(g.below(0), 0);
    }

    #[test]
    fn unit_vectors_are_unit_and_centred() {
        let mut g = Pcg32::new(9, 2);
        let mut mean = Vector3::zeros();
        for _ in 0..20_000 {
            let v = g.unit_vector();
            assert!((v.norm() - 1.0).abs() < 1e-12);
            mean += v.into_inner();
        }
        assert!((mean / 20_000.0).norm() < 0.02);
    }
}
