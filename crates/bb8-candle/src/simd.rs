//! Runtime SIMD dispatch for the loops that are ours, not the GEMM's.
//!
//! The GEMM (the `gemm` crate under candle's matmul) picks AVX2 or AVX-512
//! kernels at run time, but the code around it (the frame's resize, im2col,
//! the conv epilogues) is compiled for the crate's target: baseline x86-64
//! (SSE2) in a portable build. [`dispatch`] runs a [`Kernel`] inside a
//! function compiled for the best instruction set the CPU reports (pulp's
//! detection), so the loops it inlines are vectorized with it. A kernel's
//! [`Kernel::run`] must be `#[inline(always)]`, and so must everything it
//! calls that should get the wider instructions: a function that is not
//! inlined keeps the baseline code (a closure would, which is why kernels are
//! structs). Rust fuses no multiply-adds and LLVM does not reorder float
//! operations, so the values are the same at every level; only the speed
//! changes. Where pulp knows no levels (or without its CPU detection) the
//! kernel just runs. The direct convolution (`ops/direct.rs`) is the one
//! exception: it calls pulp's vector operations itself, with multiply-adds
//! fused where the CPU has FMA, and its values are the same on all such
//! CPUs.

/// A loop nest to run under [`dispatch`].
pub(crate) trait Kernel {
    /// What the loops return.
    type Output;
    /// The loops; implementations must be `#[inline(always)]`.
    fn run(self) -> Self::Output;
}

/// Adapts a [`Kernel`] to pulp's entry point.
struct Run<K>(K);

impl<K: Kernel> pulp::WithSimd for Run<K> {
    type Output = K::Output;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        self.0.run()
    }
}

/// Runs `kernel` compiled for the best SIMD level this CPU has (see the module docs).
#[inline(always)]
pub(crate) fn dispatch<K: Kernel>(kernel: K) -> K::Output {
    pulp::Arch::new().dispatch(Run(kernel))
}
