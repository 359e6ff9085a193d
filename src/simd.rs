//! The portable SIMD layer: the CPU's vector kernels are written once, over
//! [`pulp`]'s width-generic [`pulp::Simd`] vectors, and run at the widest level the
//! machine has, chosen at run time.
//!
//! Entry points: [`Level`] (the instruction-set levels: [`Level::Avx512`] 16 lanes,
//! [`Level::Avx2`] 8 lanes with FMA machines' AVX2, [`Level::Neon`] 4 lanes on aarch64,
//! [`Level::Scalar`] the reference passes), [`detected`] (the best the machine runs),
//! [`chosen`] (that, or a lower level forced by the `SOFTSUB_SIMD` environment
//! variable: `auto`, `avx512`, `avx2`, `neon`, `scalar`), [`Kernel`] + [`dispatch`]
//! (run a kernel at a level), and [`Lanes`], the few per-level primitives pulp's
//! generic vectors lack (broadcasting a 4-float row, summing 4-lane groups, gathers,
//! float ↔ index conversions, masks as bits). Everything else a kernel does is
//! pulp's generic arithmetic.
//!
//! Why pulp: it is the one of the candidates (`pulp`, `wide`, `multiversion`) that
//! gives a width-generic vector type *and* runtime dispatch over AVX-512, AVX2+FMA
//! and NEON in one crate (faer's SIMD layer); `wide` picks its width at compile time,
//! and `multiversion` compiles scalar code several times and leaves vectorising to
//! the compiler, which cannot keep each pair's force bit for bit the scalar one while
//! reordering it.
//!
//! Bit for bit: kernels use only IEEE-exact operations in the scalar code's order
//! (add, sub, mul, div and sqrt, never a fused multiply-add), so each lane computes
//! what the scalar reference computes.

use std::sync::OnceLock;

pub use pulp::Simd;

/// The environment variable that forces a lower SIMD level (see [`chosen`]).
pub const ENV: &str = "SOFTSUB_SIMD";

/// An instruction-set level of the vector kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    /// No vector kernels: the scalar reference passes.
    Scalar,
    /// aarch64 NEON, 4 `f32` lanes.
    Neon,
    /// x86-64 AVX2 with FMA (x86-64-v3), 8 `f32` lanes.
    Avx2,
    /// x86-64 AVX-512 F/BW/CD/DQ/VL (x86-64-v4), 16 `f32` lanes.
    Avx512,
}

/// Every level, lowest first.
pub const LEVELS: [Level; 4] = [Level::Scalar, Level::Neon, Level::Avx2, Level::Avx512];

impl Level {
    /// The name `SOFTSUB_SIMD`, `softsub info` and the run log use.
    pub fn name(self) -> &'static str {
        match self {
            Level::Scalar => "scalar",
            Level::Neon => "neon",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    /// `f32` lanes a vector holds at this level (1 for the scalar passes).
    pub fn lanes(self) -> usize {
        match self {
            Level::Scalar => 1,
            Level::Neon => 4,
            Level::Avx2 => 8,
            Level::Avx512 => 16,
        }
    }

    /// Whether this machine runs this level.
    pub fn supported(self) -> bool {
        match self {
            Level::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => pulp::x86::V3::try_new().is_some(),
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => pulp::x86::V4::try_new().is_some(),
            #[cfg(target_arch = "aarch64")]
            Level::Neon => pulp::aarch64::Neon::try_new().is_some(),
            #[allow(unreachable_patterns)] // which arms remain depends on the target
            _ => false,
        }
    }

    /// The level named `s` (case-insensitive), or `None`.
    pub fn parse(s: &str) -> Option<Level> {
        LEVELS
            .into_iter()
            .find(|l| l.name().eq_ignore_ascii_case(s.trim()))
    }
}

impl std::fmt::Display for Level {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A bad `SOFTSUB_SIMD`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LevelError {
    #[error(
        "{ENV}={value:?} is not a SIMD level: use auto, avx512, avx2, neon or scalar \
         (the machine runs {best} at best)"
    )]
    Unknown { value: String, best: Level },
    #[error(
        "{ENV}={value} asks for a level this machine does not run: it runs {best} at \
         best (a lower level can be forced, a higher one cannot)"
    )]
    Unsupported { value: Level, best: Level },
}

/// Every level this machine runs, lowest first (always [`Level::Scalar`]).
pub fn supported() -> Vec<Level> {
    LEVELS.into_iter().filter(|l| l.supported()).collect()
}

/// The best level this machine runs.
pub fn detected() -> Level {
    static BEST: OnceLock<Level> = OnceLock::new();
    *BEST.get_or_init(|| {
        LEVELS
            .into_iter()
            .rev()
            .find(|l| l.supported())
            .unwrap_or(Level::Scalar)
    })
}

/// The level `value` (a `SOFTSUB_SIMD` value; `None` or `auto`: [`detected`]) asks
/// for on this machine, or why it cannot be had.
pub fn level_for(value: Option<&str>) -> Result<Level, LevelError> {
    let best = detected();
    let Some(v) = value.map(str::trim).filter(|v| !v.is_empty()) else {
        return Ok(best);
    };
    if v.eq_ignore_ascii_case("auto") {
        return Ok(best);
    }
    let level = Level::parse(v).ok_or_else(|| LevelError::Unknown {
        value: v.to_string(),
        best,
    })?;
    if !level.supported() {
        return Err(LevelError::Unsupported { value: level, best });
    }
    Ok(level)
}

/// The level `SOFTSUB_SIMD` asks for ([`level_for`] of its value), read once.
pub fn from_env() -> Result<Level, LevelError> {
    static CHOSEN: OnceLock<Result<Level, LevelError>> = OnceLock::new();
    CHOSEN
        .get_or_init(|| level_for(std::env::var(ENV).ok().as_deref()))
        .clone()
}

/// The level the CPU solver runs at by default: [`from_env`], or [`detected`] where
/// `SOFTSUB_SIMD` is bad (the command line refuses such a value before it gets here,
/// through [`from_env`]).
pub fn chosen() -> Level {
    from_env().unwrap_or_else(|_| detected())
}

/// For a test of the vector kernels: every vector level this machine runs (they are
/// all tested), after a line naming them and the levels it cannot test here (a
/// missing instruction set is reported, never a failure: it cannot be installed). The
/// line goes to the process's stderr uncaptured, so a passing test still says it.
#[doc(hidden)]
pub fn vector_levels_for_test(test: &str) -> Vec<Level> {
    let (run, missing): (Vec<Level>, Vec<Level>) = LEVELS
        .into_iter()
        .filter(|&l| l != Level::Scalar && level_exists_on_this_arch(l))
        .partition(|l| l.supported());
    let names = |v: &[Level]| v.iter().map(|l| l.name()).collect::<Vec<_>>().join(", ");
    // Written to the stderr handle itself, not through `eprintln!`, which the test
    // harness captures: the line shows in every run's log (CI's included), passing or
    // not.
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "SIMD {test}: tested at scalar{}{}; {}",
        if run.is_empty() { "" } else { ", " },
        names(&run),
        if missing.is_empty() {
            "every level of this architecture tested".to_string()
        } else {
            format!("not tested, this machine lacks: {}", names(&missing))
        }
    );
    run
}

/// Whether `level` is one of this architecture's.
fn level_exists_on_this_arch(level: Level) -> bool {
    match level {
        Level::Scalar => true,
        Level::Avx2 | Level::Avx512 => cfg!(target_arch = "x86_64"),
        Level::Neon => cfg!(target_arch = "aarch64"),
    }
}

/// A vector kernel: [`Kernel::run`] is written once over any [`Lanes`] level and
/// must be `#[inline(always)]`, as everything it calls, so that it compiles inside
/// the level's target features.
pub trait Kernel {
    type Output;
    fn run<S: Lanes>(self, simd: S) -> Self::Output;
}

/// Runs `kernel` at `level` (`None`: the level is [`Level::Scalar`], or this machine
/// does not run it; the caller takes its scalar pass).
#[inline]
pub fn dispatch<K: Kernel>(level: Level, kernel: K) -> Option<K::Output> {
    match level {
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => {
            let s = pulp::x86::V4::try_new()?;
            Some(s.vectorize(
                #[inline(always)]
                || kernel.run(s),
            ))
        }
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => {
            let s = pulp::x86::V3::try_new()?;
            Some(s.vectorize(
                #[inline(always)]
                || kernel.run(s),
            ))
        }
        #[cfg(target_arch = "aarch64")]
        Level::Neon => {
            let s = pulp::aarch64::Neon::try_new()?;
            Some(s.vectorize(
                #[inline(always)]
                || kernel.run(s),
            ))
        }
        _ => None,
    }
}

/// The per-level primitives the kernels need beyond [`pulp::Simd`]'s generic
/// arithmetic. Each is exact (loads, stores, shuffles, exact integer conversions)
/// so that kernels stay bit for bit the scalar code.
pub trait Lanes: Simd {
    /// This level.
    const LEVEL: Level;

    /// `row` repeated across the vector: lane `l` holds `row[l % 4]`.
    fn tile4(self, row: &[f32; 4]) -> Self::f32s;

    /// `out[b] += Σ_t v[4 t + b]` (the 4-lane groups summed in a fixed order, then
    /// added).
    fn add_groups4(self, out: &mut [f32; 4], v: Self::f32s);

    /// Lanes `m` of `base[idx[l]]`, 0 elsewhere.
    ///
    /// # Safety
    /// `base.add(idx[l])` is readable for every lane `l` of `m`.
    unsafe fn gather(self, base: *const f32, idx: Self::u32s, m: Self::m32s) -> Self::f32s;

    /// Lanes `m` of `(base[idx[l]], base[idx[l] + 1])` as two vectors (the first
    /// floats, the second floats; 0 elsewhere): the same values as two
    /// [`Lanes::gather`]s, where a level can load each pair at once.
    ///
    /// # Safety
    /// `base.add(idx[l] + 1)` is readable for every lane `l` of `m`.
    #[inline(always)]
    unsafe fn gather_pairs(
        self,
        base: *const f32,
        idx: Self::u32s,
        m: Self::m32s,
    ) -> [Self::f32s; 2] {
        // SAFETY: the caller's.
        unsafe { [self.gather(base, idx, m), self.gather(base.add(1), idx, m)] }
    }

    /// `x` truncated towards zero to an integer, lane by lane, for `0 <= x < 2^31`
    /// (what `x as u32` gives there; other lanes are unspecified).
    fn trunc_index(self, x: Self::f32s) -> Self::u32s;

    /// `k as f32` lane by lane, for `k < 2^31`.
    fn index_f32(self, k: Self::u32s) -> Self::f32s;

    /// Bit `l` set for each lane `l` of `m`.
    fn bits(self, m: Self::m32s) -> u64;

    /// The mask of the lanes whose bit is set in `bits`.
    fn mask_of(self, bits: u64) -> Self::m32s;

    /// `LANES` floats from `at` (no alignment needed).
    ///
    /// # Safety
    /// `at..at + LANES` is readable.
    #[inline(always)]
    unsafe fn load(self, at: *const f32) -> Self::f32s {
        // SAFETY: the caller's; every f32 bit pattern is a valid lane.
        unsafe { std::ptr::read_unaligned(at as *const Self::f32s) }
    }

    /// `v` into `LANES` floats at `at`.
    ///
    /// # Safety
    /// `at..at + LANES` is writable.
    #[inline(always)]
    unsafe fn store(self, at: *mut f32, v: Self::f32s) {
        // SAFETY: the caller's.
        unsafe { std::ptr::write_unaligned(at as *mut Self::f32s, v) }
    }

    /// `LANES` `u32`s from `at`.
    ///
    /// # Safety
    /// `at..at + LANES` is readable.
    #[inline(always)]
    unsafe fn load_u32(self, at: *const u32) -> Self::u32s {
        // SAFETY: the caller's.
        unsafe { std::ptr::read_unaligned(at as *const Self::u32s) }
    }

    /// Lane `l` holds `l` (`0..LANES`).
    #[inline(always)]
    fn iota(self) -> Self::u32s {
        const IOTA: [u32; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15];
        // SAFETY: LANES <= 16 u32s of IOTA.
        unsafe { self.load_u32(IOTA.as_ptr()) }
    }
}

/// The x86-64 levels, through pulp's feature-checked wrappers of `std::arch`.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Lanes, Level};
    use bytemuck::cast;
    use pulp::x86::{V3, V4};
    use std::arch::x86_64::{__m128, __m128i, __m256, __m256d, __m256i, __m512, __m512i};

    impl Lanes for V3 {
        const LEVEL: Level = Level::Avx2;

        #[inline(always)]
        fn tile4(self, row: &[f32; 4]) -> pulp::f32x8 {
            let r: __m128 = cast(*row);
            cast(self.avx._mm256_broadcast_ps(&r))
        }

        #[inline(always)]
        fn add_groups4(self, out: &mut [f32; 4], v: pulp::f32x8) {
            let v: __m256 = cast(v);
            let s = self.sse._mm_add_ps(
                self.avx._mm256_castps256_ps128(v),
                self.avx._mm256_extractf128_ps::<1>(v),
            );
            *out = cast(self.sse._mm_add_ps(cast(*out), s));
        }

        #[inline(always)]
        unsafe fn gather(self, base: *const f32, idx: pulp::u32x8, m: pulp::m32x8) -> pulp::f32x8 {
            let zero = self.avx._mm256_setzero_ps();
            // SAFETY: the caller's (masked-off lanes read nothing).
            cast(unsafe {
                self.avx2._mm256_mask_i32gather_ps::<4>(
                    zero,
                    base,
                    cast::<_, __m256i>(idx),
                    cast(m),
                )
            })
        }

        #[inline(always)]
        unsafe fn gather_pairs(
            self,
            base: *const f32,
            idx: pulp::u32x8,
            m: pulp::m32x8,
        ) -> [pulp::f32x8; 2] {
            // One 8-byte gather a half (the scale 4 counts idx in floats), masks widened
            // to 64 bits, then the pairs split apart.
            let (avx, avx2) = (self.avx, self.avx2);
            let (idx, m): (__m256i, __m256i) = (cast(idx), cast(m));
            let zero = avx._mm256_setzero_pd();
            let wide = |k: __m128i| cast::<__m256i, __m256d>(avx2._mm256_cvtepi32_epi64(k));
            let base = base as *const f64;
            // SAFETY: the caller's (masked-off lanes read nothing).
            let (lo, hi) = unsafe {
                (
                    avx2._mm256_mask_i32gather_pd::<4>(
                        zero,
                        base,
                        avx._mm256_castsi256_si128(idx),
                        wide(avx._mm256_castsi256_si128(m)),
                    ),
                    avx2._mm256_mask_i32gather_pd::<4>(
                        zero,
                        base,
                        avx2._mm256_extracti128_si256::<1>(idx),
                        wide(avx2._mm256_extracti128_si256::<1>(m)),
                    ),
                )
            };
            let (lo, hi) = (avx._mm256_castpd_ps(lo), avx._mm256_castpd_ps(hi));
            // [a0 a1 a4 a5 | a2 a3 a6 a7], then the 64-bit quarters in order.
            let order = |v: __m256| -> pulp::f32x8 {
                cast(avx2._mm256_permute4x64_pd::<0b11_01_10_00>(avx._mm256_castps_pd(v)))
            };
            [
                order(avx._mm256_shuffle_ps::<0b10_00_10_00>(lo, hi)),
                order(avx._mm256_shuffle_ps::<0b11_01_11_01>(lo, hi)),
            ]
        }

        #[inline(always)]
        fn trunc_index(self, x: pulp::f32x8) -> pulp::u32x8 {
            cast(self.avx._mm256_cvttps_epi32(cast(x)))
        }

        #[inline(always)]
        fn index_f32(self, k: pulp::u32x8) -> pulp::f32x8 {
            cast(self.avx._mm256_cvtepi32_ps(cast(k)))
        }

        #[inline(always)]
        fn bits(self, m: pulp::m32x8) -> u64 {
            self.avx._mm256_movemask_ps(cast(m)) as u32 as u64
        }

        #[inline(always)]
        fn mask_of(self, bits: u64) -> pulp::m32x8 {
            const BIT: [u32; 8] = [1, 2, 4, 8, 16, 32, 64, 128];
            let b: __m256i = cast(BIT);
            let set = self
                .avx2
                ._mm256_and_si256(self.avx._mm256_set1_epi32(bits as i32), b);
            cast(self.avx2._mm256_cmpeq_epi32(set, b))
        }
    }

    impl Lanes for V4 {
        const LEVEL: Level = Level::Avx512;

        #[inline(always)]
        fn tile4(self, row: &[f32; 4]) -> pulp::f32x16 {
            let r: __m128 = cast(*row);
            cast(self.avx512f._mm512_broadcast_f32x4(r))
        }

        #[inline(always)]
        fn add_groups4(self, out: &mut [f32; 4], v: pulp::f32x16) {
            // (g0 + g2) + (g1 + g3)
            let v: __m512 = cast(v);
            let lo = self.avx512f._mm512_castps512_ps256(v);
            let hi = cast::<_, __m256>(self.avx512f._mm512_extractf64x4_pd::<1>(cast(v)));
            let h = self.avx._mm256_add_ps(lo, hi);
            let s = self.sse._mm_add_ps(
                self.avx._mm256_castps256_ps128(h),
                self.avx._mm256_extractf128_ps::<1>(h),
            );
            *out = cast(self.sse._mm_add_ps(cast(*out), s));
        }

        #[inline(always)]
        unsafe fn gather(self, base: *const f32, idx: pulp::u32x16, m: pulp::b16) -> pulp::f32x16 {
            let zero = self.avx512f._mm512_setzero_ps();
            // SAFETY: the caller's (masked-off lanes read nothing).
            cast(unsafe {
                self.avx512f
                    ._mm512_mask_i32gather_ps::<4>(zero, m.0, cast::<_, __m512i>(idx), base)
            })
        }

        #[inline(always)]
        unsafe fn gather_pairs(
            self,
            base: *const f32,
            idx: pulp::u32x16,
            m: pulp::b16,
        ) -> [pulp::f32x16; 2] {
            // One 8-byte gather a half (lanes 0-7 with mask bits 0-7, 8-15 with 8-15;
            // the scale 4 counts idx in floats), then the pairs split apart.
            let f = self.avx512f;
            let idx: __m512i = cast(idx);
            let zero = f._mm512_setzero_pd();
            let base = base as *const f64;
            // SAFETY: the caller's (masked-off lanes read nothing).
            let (lo, hi) = unsafe {
                (
                    f._mm512_mask_i32gather_pd::<4>(
                        zero,
                        m.0 as u8,
                        f._mm512_castsi512_si256(idx),
                        base,
                    ),
                    f._mm512_mask_i32gather_pd::<4>(
                        zero,
                        (m.0 >> 8) as u8,
                        f._mm512_extracti64x4_epi64::<1>(idx),
                        base,
                    ),
                )
            };
            let (lo, hi) = (f._mm512_castpd_ps(lo), f._mm512_castpd_ps(hi));
            let first: __m512i =
                cast([0i32, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30]);
            let second: __m512i =
                cast([1i32, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31]);
            [
                cast(f._mm512_permutex2var_ps(lo, first, hi)),
                cast(f._mm512_permutex2var_ps(lo, second, hi)),
            ]
        }

        #[inline(always)]
        fn trunc_index(self, x: pulp::f32x16) -> pulp::u32x16 {
            cast(self.avx512f._mm512_cvttps_epi32(cast(x)))
        }

        #[inline(always)]
        fn index_f32(self, k: pulp::u32x16) -> pulp::f32x16 {
            cast(self.avx512f._mm512_cvtepi32_ps(cast(k)))
        }

        #[inline(always)]
        fn bits(self, m: pulp::b16) -> u64 {
            m.0 as u64
        }

        #[inline(always)]
        fn mask_of(self, bits: u64) -> pulp::b16 {
            pulp::b16(bits as u16)
        }
    }
}

/// The aarch64 level: NEON, 4 lanes (no gather instruction: lane by lane).
#[cfg(target_arch = "aarch64")]
mod arm {
    use super::{Lanes, Level, Simd};
    use bytemuck::cast;
    use pulp::aarch64::Neon;

    impl Lanes for Neon {
        const LEVEL: Level = Level::Neon;

        #[inline(always)]
        fn tile4(self, row: &[f32; 4]) -> pulp::f32x4 {
            cast(*row)
        }

        #[inline(always)]
        fn add_groups4(self, out: &mut [f32; 4], v: pulp::f32x4) {
            let v: [f32; 4] = cast(v);
            for (o, x) in out.iter_mut().zip(v) {
                *o += x;
            }
        }

        #[inline(always)]
        unsafe fn gather(self, base: *const f32, idx: pulp::u32x4, m: pulp::m32x4) -> pulp::f32x4 {
            let (idx, m): ([u32; 4], [u32; 4]) = (cast(idx), cast(m));
            let mut out = [0f32; 4];
            for l in 0..4 {
                if m[l] != 0 {
                    // SAFETY: the caller's.
                    out[l] = unsafe { *base.add(idx[l] as usize) };
                }
            }
            cast(out)
        }

        #[inline(always)]
        fn trunc_index(self, x: pulp::f32x4) -> pulp::u32x4 {
            let x: [f32; 4] = cast(x);
            cast(x.map(|x| x as u32))
        }

        #[inline(always)]
        fn index_f32(self, k: pulp::u32x4) -> pulp::f32x4 {
            let k: [u32; 4] = cast(k);
            cast(k.map(|k| k as f32))
        }

        #[inline(always)]
        fn bits(self, m: pulp::m32x4) -> u64 {
            let m: [u32; 4] = cast(m);
            (0..4).fold(0, |b, l| b | (((m[l] != 0) as u64) << l))
        }

        #[inline(always)]
        fn mask_of(self, bits: u64) -> pulp::m32x4 {
            let b = self.splat_u32s(bits as u32);
            let lane = cast::<[u32; 4], pulp::u32x4>([1, 2, 4, 8]);
            self.equal_u32s(self.and_u32s(b, lane), lane)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse_and_order() {
        for l in LEVELS {
            assert_eq!(Level::parse(l.name()), Some(l));
            assert_eq!(Level::parse(&l.name().to_uppercase()), Some(l));
        }
        assert_eq!(Level::parse("sse9"), None);
        assert!(Level::Scalar.supported());
        assert!(supported().contains(&detected()));
        assert_eq!(level_for(None), Ok(detected()));
        assert_eq!(level_for(Some("auto")), Ok(detected()));
        assert_eq!(level_for(Some("scalar")), Ok(Level::Scalar));
        assert!(matches!(
            level_for(Some("avx9")),
            Err(LevelError::Unknown { .. })
        ));
        for l in LEVELS.into_iter().filter(|l| !l.supported()) {
            let e = level_for(Some(l.name())).unwrap_err();
            assert!(e.to_string().contains("at best"), "{e}");
        }
        eprintln!(
            "SIMD levels this machine runs: {}",
            supported()
                .iter()
                .map(|l| l.name())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }

    /// Every primitive of every level this machine runs against its definition.
    #[test]
    fn primitives_do_what_they_say_on_every_level() {
        struct Check;
        impl Kernel for Check {
            type Output = ();
            #[inline(always)]
            fn run<S: Lanes>(self, s: S) {
                let w = S::LEVEL.lanes();
                assert_eq!(w * 4, std::mem::size_of::<S::f32s>(), "{:?}", S::LEVEL);
                let row = [1.5f32, -2.0, 0.25, 1e-7];
                let t: Vec<f32> = bytemuck::cast_slice(&[s.tile4(&row)]).to_vec();
                for (l, x) in t.iter().enumerate() {
                    assert_eq!(*x, row[l % 4]);
                }
                let v: Vec<f32> = (0..w).map(|l| l as f32 * 0.5 - 3.0).collect();
                // SAFETY: w floats.
                let vv = unsafe { s.load(v.as_ptr()) };
                let mut out = [1.0f32, 2.0, 3.0, 4.0];
                s.add_groups4(&mut out, vv);
                for b in 0..4 {
                    let want: f32 =
                        [1.0f32, 2.0, 3.0, 4.0][b] + (0..w / 4).map(|t| v[4 * t + b]).sum::<f32>();
                    assert_eq!(out[b], want, "{:?} group {b}", S::LEVEL);
                }
                let table: Vec<f32> = (0..40).map(|k| k as f32 * 1.25).collect();
                let idx: Vec<u32> = (0..w as u32).map(|l| (l * 7) % 40).collect();
                for bits in [0u64, 1, 0b1010, (1u64 << w) - 1, 1u64 << (w - 1)] {
                    let m = s.mask_of(bits);
                    assert_eq!(s.bits(m), bits, "{:?}", S::LEVEL);
                    // SAFETY: every index + 1 < 40 (the last lane's 7 (w - 1) % 40 < 39).
                    let [pa, pb] =
                        unsafe { s.gather_pairs(table.as_ptr(), s.load_u32(idx.as_ptr()), m) };
                    let (pa, pb): (Vec<f32>, Vec<f32>) = (
                        bytemuck::cast_slice(&[pa]).to_vec(),
                        bytemuck::cast_slice(&[pb]).to_vec(),
                    );
                    for l in 0..w {
                        let on = bits >> l & 1 == 1;
                        let i = idx[l] as usize;
                        let want = if on {
                            (table[i], table[i + 1])
                        } else {
                            (0.0, 0.0)
                        };
                        assert_eq!((pa[l], pb[l]), want, "{:?} pair lane {l}", S::LEVEL);
                    }
                    // SAFETY: every index < 40.
                    let g = unsafe { s.gather(table.as_ptr(), s.load_u32(idx.as_ptr()), m) };
                    let g: Vec<f32> = bytemuck::cast_slice(&[g]).to_vec();
                    for l in 0..w {
                        let want = if bits >> l & 1 == 1 {
                            table[idx[l] as usize]
                        } else {
                            0.0
                        };
                        assert_eq!(g[l], want, "{:?} lane {l} bits {bits:b}", S::LEVEL);
                    }
                }
                let x: Vec<f32> = (0..w).map(|l| l as f32 * 3.7 + 0.99).collect();
                // SAFETY: w floats.
                let k = s.trunc_index(unsafe { s.load(x.as_ptr()) });
                let kf: Vec<f32> = bytemuck::cast_slice(&[s.index_f32(k)]).to_vec();
                let k: Vec<u32> = bytemuck::cast_slice(&[k]).to_vec();
                for l in 0..w {
                    assert_eq!(k[l], x[l] as u32);
                    assert_eq!(kf[l], (x[l] as u32) as f32);
                }
                let io: Vec<u32> = bytemuck::cast_slice(&[s.iota()]).to_vec();
                assert_eq!(io, (0..w as u32).collect::<Vec<_>>());
            }
        }
        for level in supported() {
            let ran = dispatch(level, Check).is_some();
            assert_eq!(ran, level != Level::Scalar, "{level}");
            eprintln!("SIMD primitives checked at {level}");
        }
    }
}
