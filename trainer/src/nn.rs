//! A small, explicit layer library on faer: every layer has a forward pass that fills a cache the caller owns
//! and a backward pass that accumulates parameter gradients from that cache. Tensors are plain row-major
//! `f32` slices `(rows, width)`; images are `(channels, side, side)` per sample at the input and
//! `(side, side, channels)` after the first convolution. Small matrices, so every product runs `Par::Seq`.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------------------------------------------------
// Matrix products (row-major)

/// Clears the upper halves of the vector registers after a faer product. faer's AVX-512 kernels return
/// with them dirty, and on this Xeon every later SSE-encoded instruction (libm's `expf`, and all of our
/// baseline-x86-64 code) then pays a state-transition penalty: Swish over 98k values took 15 ms instead
/// of 0.45 ms (`cargo run --release -p tender-trainer --example layer_timing`).
#[inline]
fn clear_upper_registers() {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx")]
        fn zero_upper() {
            std::arch::x86_64::_mm256_zeroupper()
        }
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: `zero_upper` only needs AVX, which was just detected on this CPU.
            unsafe { zero_upper() }
        }
    }
}

fn accum(add: bool) -> Accum {
    if add { Accum::Add } else { Accum::Replace }
}

/// `y (m×n) [+]= a (m×k) · b (k×n)`.
pub fn gemm(y: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize, add: bool) {
    if m == 0 || n == 0 {
        return;
    }
    let y = MatMut::from_row_major_slice_mut(&mut y[..m * n], m, n);
    let a = MatRef::from_row_major_slice(&a[..m * k], m, k);
    let b = MatRef::from_row_major_slice(&b[..k * n], k, n);
    matmul(y, accum(add), a, b, 1.0f32, Par::Seq);
    clear_upper_registers();
}

/// `y (k×n) [+]= aᵀ · b` for `a (m×k)`, `b (m×n)`: weight gradients.
pub fn gemm_at_b(y: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize, add: bool) {
    if k == 0 || n == 0 {
        return;
    }
    let y = MatMut::from_row_major_slice_mut(&mut y[..k * n], k, n);
    let a = MatRef::from_row_major_slice(&a[..m * k], m, k);
    let b = MatRef::from_row_major_slice(&b[..m * n], m, n);
    matmul(y, accum(add), a.transpose(), b, 1.0f32, Par::Seq);
    clear_upper_registers();
}

/// `y (m×k) [+]= a · bᵀ` for `a (m×n)`, `b (k×n)`: input gradients.
pub fn gemm_a_bt(y: &mut [f32], a: &[f32], b: &[f32], m: usize, n: usize, k: usize, add: bool) {
    if m == 0 || k == 0 {
        return;
    }
    let y = MatMut::from_row_major_slice_mut(&mut y[..m * k], m, k);
    let a = MatRef::from_row_major_slice(&a[..m * n], m, n);
    let b = MatRef::from_row_major_slice(&b[..k * n], k, n);
    matmul(y, accum(add), a, b.transpose(), 1.0f32, Par::Seq);
    clear_upper_registers();
}

/// Resizes a buffer without shrinking its allocation (steady-state forward passes do not allocate).
pub fn fit(buffer: &mut Vec<f32>, len: usize) {
    buffer.resize(len, 0.0);
}

// ---------------------------------------------------------------------------------------------------------
// Parameters and initialization

/// One trainable tensor with its gradient.
#[derive(Clone, Debug)]
pub struct Param {
    pub value: Vec<f32>,
    pub grad: Vec<f32>,
    /// Logical shape, recorded in checkpoints.
    pub shape: Vec<usize>,
}

impl Param {
    pub fn new(value: Vec<f32>, shape: Vec<usize>) -> Param {
        assert_eq!(value.len(), shape.iter().product::<usize>());
        let grad = vec![0.0; value.len()];
        Param { value, grad, shape }
    }
    pub fn zeros(shape: Vec<usize>) -> Param {
        Param::new(vec![0.0; shape.iter().product()], shape)
    }
}

/// Anything holding parameters: visiting them in a fixed order serves the optimizer, checkpoints,
/// gradient reduction and the finite-difference tests alike.
pub trait Module {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param));

    fn zero_grad(&mut self) {
        self.visit("", &mut |_, p| p.grad.iter_mut().for_each(|g| *g = 0.0));
    }
    fn parameter_count(&mut self) -> usize {
        let mut n = 0;
        self.visit("", &mut |_, p| n += p.value.len());
        n
    }
}

/// A standard normal draw (Box-Muller), so that initialization needs no extra crate.
pub fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random::<f32>().max(1e-12);
    let u2: f32 = rng.random::<f32>();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Weight initializations named after the ML-Agents code they reproduce (`docs/algorithms.md` §2.3, §2.8).
#[derive(Clone, Copy, Debug)]
pub enum Init {
    /// Kaiming normal (fan-in, linear gain) times a factor: std = factor / sqrt(fan_in).
    KaimingNormal(f32),
    /// Normal(0, 1) times a fixed std (entity embeddings and attention: sqrt(0.125 / h)).
    Normal(f32),
    /// Xavier uniform: U(±sqrt(6 / (fan_in + fan_out))).
    XavierUniform,
    /// PyTorch's default for Conv2d and Linear: U(±1 / sqrt(fan_in)).
    TorchDefault,
}

fn init_weights(init: Init, fan_in: usize, fan_out: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n = fan_in * fan_out;
    match init {
        Init::KaimingNormal(factor) => {
            let std = factor / (fan_in as f32).sqrt();
            (0..n).map(|_| std * standard_normal(rng)).collect()
        }
        Init::Normal(std) => (0..n).map(|_| std * standard_normal(rng)).collect(),
        Init::XavierUniform => {
            let a = (6.0 / (fan_in + fan_out) as f32).sqrt();
            (0..n).map(|_| rng.random_range(-a..a)).collect()
        }
        Init::TorchDefault => {
            let a = 1.0 / (fan_in as f32).sqrt();
            (0..n).map(|_| rng.random_range(-a..a)).collect()
        }
    }
}

// ---------------------------------------------------------------------------------------------------------
// Activations

/// Element-wise activation functions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    Identity,
    /// Slope 0.01 for negative inputs (ML-Agents' visual encoders).
    LeakyRelu,
    /// x · sigmoid(x) (ML-Agents' LinearEncoder).
    Swish,
}

const LEAKY_SLOPE: f32 = 0.01;

#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl Activation {
    pub fn apply(self, pre: &[f32], out: &mut [f32]) {
        match self {
            Activation::Identity => out.copy_from_slice(pre),
            Activation::LeakyRelu => {
                for (o, &x) in out.iter_mut().zip(pre) {
                    *o = if x > 0.0 { x } else { LEAKY_SLOPE * x };
                }
            }
            Activation::Swish => {
                for (o, &x) in out.iter_mut().zip(pre) {
                    *o = x * sigmoid(x);
                }
            }
        }
    }
    /// Turns `d out` into `d pre` in place.
    pub fn backward(self, pre: &[f32], grad: &mut [f32]) {
        match self {
            Activation::Identity => {}
            Activation::LeakyRelu => {
                for (g, &x) in grad.iter_mut().zip(pre) {
                    if x <= 0.0 {
                        *g *= LEAKY_SLOPE;
                    }
                }
            }
            Activation::Swish => {
                for (g, &x) in grad.iter_mut().zip(pre) {
                    let s = sigmoid(x);
                    *g *= s + x * s * (1.0 - s);
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------------------
// Dense (linear + activation)

/// `out = act(x · W + b)`, W stored `(inputs, outputs)`.
#[derive(Clone, Debug)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    pub activation: Activation,
    pub weight: Param,
    pub bias: Param,
}

/// What a dense layer's backward pass needs from its forward pass.
#[derive(Clone, Debug, Default)]
pub struct DenseCache {
    pub rows: usize,
    pub pre: Vec<f32>,
    pub out: Vec<f32>,
}

impl Dense {
    pub fn new(
        inputs: usize,
        outputs: usize,
        activation: Activation,
        init: Init,
        rng: &mut ChaCha8Rng,
    ) -> Dense {
        Dense {
            inputs,
            outputs,
            activation,
            weight: Param::new(
                init_weights(init, inputs, outputs, rng),
                vec![inputs, outputs],
            ),
            bias: Param::zeros(vec![outputs]),
        }
    }

    pub fn forward(&self, x: &[f32], rows: usize, cache: &mut DenseCache) {
        assert_eq!(x.len(), rows * self.inputs);
        cache.rows = rows;
        fit(&mut cache.pre, rows * self.outputs);
        fit(&mut cache.out, rows * self.outputs);
        for row in cache.pre.chunks_exact_mut(self.outputs) {
            row.copy_from_slice(&self.bias.value);
        }
        gemm(
            &mut cache.pre,
            x,
            &self.weight.value,
            rows,
            self.inputs,
            self.outputs,
            true,
        );
        self.activation.apply(&cache.pre, &mut cache.out);
    }

    /// `grad` holds d out on entry (it is overwritten with d pre). Accumulates parameter gradients and, if
    /// asked, writes (or adds, with `add_dx`) d x.
    pub fn backward(
        &mut self,
        x: &[f32],
        cache: &DenseCache,
        grad: &mut [f32],
        dx: Option<&mut [f32]>,
        add_dx: bool,
    ) {
        let rows = cache.rows;
        self.activation.backward(&cache.pre, grad);
        gemm_at_b(
            &mut self.weight.grad,
            x,
            grad,
            rows,
            self.inputs,
            self.outputs,
            true,
        );
        for row in grad.chunks_exact(self.outputs) {
            for (b, g) in self.bias.grad.iter_mut().zip(row) {
                *b += g;
            }
        }
        if let Some(dx) = dx {
            gemm_a_bt(
                dx,
                grad,
                &self.weight.value,
                rows,
                self.outputs,
                self.inputs,
                add_dx,
            );
        }
    }
}

impl Module for Dense {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        f(&format!("{prefix}.weight"), &mut self.weight);
        f(&format!("{prefix}.bias"), &mut self.bias);
    }
}

// ---------------------------------------------------------------------------------------------------------
// Conv2d (im2col + matmul), fused with LeakyReLU as in every ML-Agents visual encoder

/// Memory order of a convolution's input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageLayout {
    /// `(channels, side, side)`: the world's observation planes.
    ChannelsFirst,
    /// `(side, side, channels)`: what a convolution outputs.
    ChannelsLast,
}

/// A square, unpadded 2-d convolution followed by LeakyReLU. Output is channels-last.
#[derive(Clone, Debug)]
pub struct Conv2d {
    pub in_channels: usize,
    pub out_channels: usize,
    pub kernel: usize,
    pub stride: usize,
    pub in_side: usize,
    pub out_side: usize,
    pub layout: ImageLayout,
    /// `(in_channels · kernel², out_channels)`; the patch order follows `layout`.
    pub weight: Param,
    pub bias: Param,
}

#[derive(Clone, Debug, Default)]
pub struct ConvCache {
    pub batch: usize,
    pub cols: Vec<f32>,
    /// Backward-pass buffer for d cols, kept so that repeated steps reuse its memory.
    pub dcols: Vec<f32>,
    pub pre: Vec<f32>,
    pub out: Vec<f32>,
}

/// Copies a kernel row. The common widths get fixed-size copies: a `copy_from_slice` of 8 floats is a
/// libc `memmove` call, and im2col makes hundreds per sample (20% of training time in a profile).
#[inline]
fn copy_short(dst: &mut [f32], src: &[f32]) {
    match dst.len() {
        8 => {
            let d: &mut [f32; 8] = dst.try_into().expect("8 floats");
            *d = src.try_into().expect("8 floats");
        }
        4 => {
            let d: &mut [f32; 4] = dst.try_into().expect("4 floats");
            *d = src.try_into().expect("4 floats");
        }
        _ => dst.copy_from_slice(src),
    }
}

/// `dst += src` for a kernel row, with the same fixed-size cases as [`copy_short`].
#[inline]
fn add_short(dst: &mut [f32], src: &[f32]) {
    match dst.len() {
        8 => {
            let d: &mut [f32; 8] = dst.try_into().expect("8 floats");
            let s: &[f32; 8] = src.try_into().expect("8 floats");
            for i in 0..8 {
                d[i] += s[i];
            }
        }
        _ => {
            for (d, s) in dst.iter_mut().zip(src) {
                *d += s;
            }
        }
    }
}

/// Output side of an unpadded convolution: floor((n − k) / s) + 1.
pub const fn conv_out_side(side: usize, kernel: usize, stride: usize) -> usize {
    (side - kernel) / stride + 1
}

impl Conv2d {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        in_channels: usize,
        out_channels: usize,
        kernel: usize,
        stride: usize,
        in_side: usize,
        layout: ImageLayout,
        rng: &mut ChaCha8Rng,
    ) -> Conv2d {
        let patch = in_channels * kernel * kernel;
        Conv2d {
            in_channels,
            out_channels,
            kernel,
            stride,
            in_side,
            out_side: conv_out_side(in_side, kernel, stride),
            layout,
            weight: Param::new(
                init_weights(Init::TorchDefault, patch, out_channels, rng),
                vec![patch, out_channels],
            ),
            bias: Param::new(
                (0..out_channels)
                    .map(|_| {
                        let bound = 1.0 / (patch as f32).sqrt();
                        rng.random_range(-bound..bound)
                    })
                    .collect(),
                vec![out_channels],
            ),
        }
    }

    pub fn patch_len(&self) -> usize {
        self.in_channels * self.kernel * self.kernel
    }
    pub fn input_len(&self) -> usize {
        self.in_channels * self.in_side * self.in_side
    }
    pub fn output_len(&self) -> usize {
        self.out_channels * self.out_side * self.out_side
    }

    /// Sample `b`'s image starts at `x[b * stride + offset]` (so rows of a larger observation can be read in
    /// place).
    fn im2col(&self, x: &[f32], batch: usize, stride: usize, offset: usize, cols: &mut Vec<f32>) {
        let patch = self.patch_len();
        let pixels = self.out_side * self.out_side;
        fit(cols, batch * pixels * patch);
        let input = self.input_len();
        let k = self.kernel;
        for b in 0..batch {
            let image = &x[b * stride + offset..][..input];
            for oy in 0..self.out_side {
                for ox in 0..self.out_side {
                    let row =
                        &mut cols[((b * pixels) + oy * self.out_side + ox) * patch..][..patch];
                    match self.layout {
                        ImageLayout::ChannelsFirst => {
                            // Rows of the kernel window are contiguous in the input: copy them whole.
                            for c in 0..self.in_channels {
                                for ky in 0..k {
                                    let start = (c * self.in_side + oy * self.stride + ky)
                                        * self.in_side
                                        + ox * self.stride;
                                    copy_short(
                                        &mut row[(c * k + ky) * k..][..k],
                                        &image[start..start + k],
                                    );
                                }
                            }
                        }
                        ImageLayout::ChannelsLast => {
                            let span = k * self.in_channels;
                            for ky in 0..k {
                                let start = ((oy * self.stride + ky) * self.in_side
                                    + ox * self.stride)
                                    * self.in_channels;
                                row[ky * span..][..span]
                                    .copy_from_slice(&image[start..start + span]);
                            }
                        }
                    }
                }
            }
        }
    }

    pub fn forward(&self, x: &[f32], batch: usize, cache: &mut ConvCache) {
        assert_eq!(x.len(), batch * self.input_len());
        self.forward_strided(x, batch, self.input_len(), 0, cache);
    }

    /// [`Conv2d::forward`] on images that sit at `x[b * stride + offset..]` inside larger rows.
    pub fn forward_strided(
        &self,
        x: &[f32],
        batch: usize,
        stride: usize,
        offset: usize,
        cache: &mut ConvCache,
    ) {
        cache.batch = batch;
        self.im2col(x, batch, stride, offset, &mut cache.cols);
        let rows = batch * self.out_side * self.out_side;
        fit(&mut cache.pre, rows * self.out_channels);
        fit(&mut cache.out, rows * self.out_channels);
        for row in cache.pre.chunks_exact_mut(self.out_channels) {
            row.copy_from_slice(&self.bias.value);
        }
        gemm(
            &mut cache.pre,
            &cache.cols,
            &self.weight.value,
            rows,
            self.patch_len(),
            self.out_channels,
            true,
        );
        Activation::LeakyRelu.apply(&cache.pre, &mut cache.out);
    }

    /// `grad` holds d out (channels-last) on entry and is overwritten. `dx`, if given, is overwritten with d x.
    pub fn backward(&mut self, cache: &mut ConvCache, grad: &mut [f32], dx: Option<&mut Vec<f32>>) {
        let batch = cache.batch;
        let rows = batch * self.out_side * self.out_side;
        let patch = self.patch_len();
        Activation::LeakyRelu.backward(&cache.pre, grad);
        gemm_at_b(
            &mut self.weight.grad,
            &cache.cols,
            grad,
            rows,
            patch,
            self.out_channels,
            true,
        );
        for row in grad.chunks_exact(self.out_channels) {
            for (b, g) in self.bias.grad.iter_mut().zip(row) {
                *b += g;
            }
        }
        if let Some(dx) = dx {
            let mut dcols = std::mem::take(&mut cache.dcols);
            fit(&mut dcols, rows * patch);
            gemm_a_bt(
                &mut dcols,
                grad,
                &self.weight.value,
                rows,
                self.out_channels,
                patch,
                false,
            );
            let input = self.input_len();
            fit(dx, batch * input);
            dx.iter_mut().for_each(|v| *v = 0.0);
            let pixels = self.out_side * self.out_side;
            let k = self.kernel;
            for b in 0..batch {
                let image = &mut dx[b * input..(b + 1) * input];
                for oy in 0..self.out_side {
                    for ox in 0..self.out_side {
                        let row =
                            &dcols[((b * pixels) + oy * self.out_side + ox) * patch..][..patch];
                        // The transpose of `im2col`: add each patch row back where it was copied from.
                        match self.layout {
                            ImageLayout::ChannelsFirst => {
                                for c in 0..self.in_channels {
                                    for ky in 0..k {
                                        let start = (c * self.in_side + oy * self.stride + ky)
                                            * self.in_side
                                            + ox * self.stride;
                                        let src = &row[(c * k + ky) * k..][..k];
                                        add_short(&mut image[start..start + k], src);
                                    }
                                }
                            }
                            ImageLayout::ChannelsLast => {
                                let span = k * self.in_channels;
                                for ky in 0..k {
                                    let start = ((oy * self.stride + ky) * self.in_side
                                        + ox * self.stride)
                                        * self.in_channels;
                                    let src = &row[ky * span..][..span];
                                    for (d, g) in image[start..start + span].iter_mut().zip(src) {
                                        *d += g;
                                    }
                                }
                            }
                        }
                    }
                }
            }
            cache.dcols = dcols;
        }
    }
}

impl Module for Conv2d {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        f(&format!("{prefix}.weight"), &mut self.weight);
        f(&format!("{prefix}.bias"), &mut self.bias);
    }
}

// ---------------------------------------------------------------------------------------------------------
// Layer norm without affine parameters

/// Variance epsilon of the attention layer norms (`docs/algorithms.md` §2.3).
pub const LAYER_NORM_EPS: f32 = 1e-5;

/// `y = (x − mean) / sqrt(var + 1e-5)` per row; `inv_std` keeps 1/sqrt(var + eps) per row.
pub fn layer_norm(x: &[f32], width: usize, y: &mut Vec<f32>, inv_std: &mut Vec<f32>) {
    let rows = x.len() / width;
    fit(y, x.len());
    fit(inv_std, rows);
    for r in 0..rows {
        let xs = &x[r * width..(r + 1) * width];
        let mean = xs.iter().sum::<f32>() / width as f32;
        let var = xs.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / width as f32;
        let inv = 1.0 / (var + LAYER_NORM_EPS).sqrt();
        inv_std[r] = inv;
        for (o, v) in y[r * width..(r + 1) * width].iter_mut().zip(xs) {
            *o = (v - mean) * inv;
        }
    }
}

/// d x from d y for [`layer_norm`]: `inv · (dy − mean(dy) − y · mean(dy · y))`. Adds into `dx`.
pub fn layer_norm_backward(y: &[f32], inv_std: &[f32], dy: &[f32], width: usize, dx: &mut [f32]) {
    for (r, &inv) in inv_std.iter().enumerate() {
        let ys = &y[r * width..(r + 1) * width];
        let gs = &dy[r * width..(r + 1) * width];
        let mean_g = gs.iter().sum::<f32>() / width as f32;
        let mean_gy = gs.iter().zip(ys).map(|(g, y)| g * y).sum::<f32>() / width as f32;
        for ((d, g), y) in dx[r * width..(r + 1) * width].iter_mut().zip(gs).zip(ys) {
            *d += inv * (g - mean_g - y * mean_gy);
        }
    }
}

// ---------------------------------------------------------------------------------------------------------
// Residual self-attention with masks, then masked mean pooling (`docs/algorithms.md` §2.3)

/// Attention heads of the critic's RSA.
pub const ATTENTION_HEADS: usize = 4;
/// Score of a masked key before the softmax.
pub const MASKED_SCORE: f32 = -1e6;
/// Added to the pooling denominator.
pub const POOL_EPS: f32 = 1e-7;

/// `pool( LN( W_out · MHA(LN(X)) + LN(X) ) )` over sets of `entities` rows of width `width`.
#[derive(Clone, Debug)]
pub struct ResidualSelfAttention {
    pub width: usize,
    pub query: Dense,
    pub key: Dense,
    pub value: Dense,
    pub output: Dense,
}

#[derive(Clone, Debug, Default)]
pub struct AttentionCache {
    pub sets: usize,
    pub entities: usize,
    pub normalized: Vec<f32>,
    pub inv_std_in: Vec<f32>,
    pub q: DenseCache,
    pub k: DenseCache,
    pub v: DenseCache,
    /// Softmax weights `(sets, heads, entities, entities)`.
    pub weights: Vec<f32>,
    pub attended: Vec<f32>,
    pub o: DenseCache,
    pub residual: Vec<f32>,
    pub y: Vec<f32>,
    pub inv_std_out: Vec<f32>,
    pub mask: Vec<f32>,
    pub pooled: Vec<f32>,
}

impl ResidualSelfAttention {
    pub fn new(width: usize, rng: &mut ChaCha8Rng) -> ResidualSelfAttention {
        let init = Init::Normal((0.125 / width as f32).sqrt());
        ResidualSelfAttention {
            width,
            query: Dense::new(width, width, Activation::Identity, init, rng),
            key: Dense::new(width, width, Activation::Identity, init, rng),
            value: Dense::new(width, width, Activation::Identity, init, rng),
            output: Dense::new(width, width, Activation::Identity, init, rng),
        }
    }

    /// `x` is `(sets · entities, width)`, `mask` is `(sets · entities)` with 1 for an absent entity (its row of
    /// `x` must already be zero). Fills `cache.pooled` with `(sets, width)`.
    pub fn forward(
        &self,
        x: &[f32],
        mask: &[f32],
        sets: usize,
        entities: usize,
        cache: &mut AttentionCache,
    ) {
        let w = self.width;
        let rows = sets * entities;
        let head = w / ATTENTION_HEADS;
        let scale = 1.0 / (w as f32).sqrt(); // the full width, not the head size (`docs/algorithms.md` §2.3)
        cache.sets = sets;
        cache.entities = entities;
        cache.mask.clear();
        cache.mask.extend_from_slice(mask);
        layer_norm(x, w, &mut cache.normalized, &mut cache.inv_std_in);
        self.query.forward(&cache.normalized, rows, &mut cache.q);
        self.key.forward(&cache.normalized, rows, &mut cache.k);
        self.value.forward(&cache.normalized, rows, &mut cache.v);
        fit(
            &mut cache.weights,
            sets * ATTENTION_HEADS * entities * entities,
        );
        fit(&mut cache.attended, rows * w);
        let (q, k, v) = (&cache.q.out, &cache.k.out, &cache.v.out);
        for s in 0..sets {
            for h in 0..ATTENTION_HEADS {
                for i in 0..entities {
                    let qi = &q[(s * entities + i) * w + h * head..][..head];
                    let wrow = &mut cache.weights
                        [((s * ATTENTION_HEADS + h) * entities + i) * entities..][..entities];
                    let mut max = f32::NEG_INFINITY;
                    for (j, score) in wrow.iter_mut().enumerate() {
                        let kj = &k[(s * entities + j) * w + h * head..][..head];
                        let raw = qi.iter().zip(kj).map(|(a, b)| a * b).sum::<f32>() * scale;
                        let m = mask[s * entities + j];
                        *score = (1.0 - m) * raw + m * MASKED_SCORE;
                        max = max.max(*score);
                    }
                    let mut total = 0.0;
                    for score in wrow.iter_mut() {
                        *score = (*score - max).exp();
                        total += *score;
                    }
                    let out = &mut cache.attended[(s * entities + i) * w + h * head..][..head];
                    out.iter_mut().for_each(|o| *o = 0.0);
                    for (j, p) in wrow.iter_mut().enumerate() {
                        *p /= total;
                        let vj = &v[(s * entities + j) * w + h * head..][..head];
                        for (o, vv) in out.iter_mut().zip(vj) {
                            *o += *p * vv;
                        }
                    }
                }
            }
        }
        self.output.forward(&cache.attended, rows, &mut cache.o);
        fit(&mut cache.residual, rows * w);
        for ((r, o), n) in cache
            .residual
            .iter_mut()
            .zip(&cache.o.out)
            .zip(&cache.normalized)
        {
            *r = o + n;
        }
        layer_norm(&cache.residual, w, &mut cache.y, &mut cache.inv_std_out);
        fit(&mut cache.pooled, sets * w);
        for s in 0..sets {
            let present: f32 = (0..entities).map(|i| 1.0 - mask[s * entities + i]).sum();
            let pooled = &mut cache.pooled[s * w..(s + 1) * w];
            pooled.iter_mut().for_each(|p| *p = 0.0);
            for i in 0..entities {
                let keep = (1.0 - mask[s * entities + i]) / (present + POOL_EPS);
                for (p, y) in pooled
                    .iter_mut()
                    .zip(&cache.y[(s * entities + i) * w..][..w])
                {
                    *p += keep * y;
                }
            }
        }
    }

    /// From d pooled `(sets, width)`, accumulates parameter gradients and writes d x `(sets · entities, width)`.
    pub fn backward(&mut self, cache: &AttentionCache, dpooled: &[f32], dx: &mut Vec<f32>) {
        let w = self.width;
        let (sets, entities) = (cache.sets, cache.entities);
        let rows = sets * entities;
        let head = w / ATTENTION_HEADS;
        let scale = 1.0 / (w as f32).sqrt();
        let mask = &cache.mask;
        // Pool.
        let mut dy = vec![0.0; rows * w];
        for s in 0..sets {
            let present: f32 = (0..entities).map(|i| 1.0 - mask[s * entities + i]).sum();
            for i in 0..entities {
                let keep = (1.0 - mask[s * entities + i]) / (present + POOL_EPS);
                for (d, g) in dy[(s * entities + i) * w..][..w]
                    .iter_mut()
                    .zip(&dpooled[s * w..][..w])
                {
                    *d = keep * g;
                }
            }
        }
        // Output layer norm and residual.
        let mut dresidual = vec![0.0; rows * w];
        layer_norm_backward(&cache.y, &cache.inv_std_out, &dy, w, &mut dresidual);
        let mut dnormalized = dresidual.clone();
        let mut dattended = vec![0.0; rows * w];
        self.output.backward(
            &cache.attended,
            &cache.o,
            &mut dresidual,
            Some(&mut dattended),
            false,
        );
        // Attention.
        let (q, k, v) = (&cache.q.out, &cache.k.out, &cache.v.out);
        let mut dq = vec![0.0; rows * w];
        let mut dk = vec![0.0; rows * w];
        let mut dv = vec![0.0; rows * w];
        let mut dp = vec![0.0; entities];
        for s in 0..sets {
            for h in 0..ATTENTION_HEADS {
                for i in 0..entities {
                    let wrow = &cache.weights
                        [((s * ATTENTION_HEADS + h) * entities + i) * entities..][..entities];
                    let da = &dattended[(s * entities + i) * w + h * head..][..head];
                    for j in 0..entities {
                        let vj = &v[(s * entities + j) * w + h * head..][..head];
                        dp[j] = da.iter().zip(vj).map(|(a, b)| a * b).sum();
                        let dvj = &mut dv[(s * entities + j) * w + h * head..][..head];
                        for (d, a) in dvj.iter_mut().zip(da) {
                            *d += wrow[j] * a;
                        }
                    }
                    let weighted: f32 = wrow.iter().zip(&dp).map(|(p, d)| p * d).sum();
                    for j in 0..entities {
                        let m = mask[s * entities + j];
                        let dscore = wrow[j] * (dp[j] - weighted) * (1.0 - m) * scale;
                        if dscore == 0.0 {
                            continue;
                        }
                        let qi = (s * entities + i) * w + h * head;
                        let kj = (s * entities + j) * w + h * head;
                        for d in 0..head {
                            dq[qi + d] += dscore * k[kj + d];
                            dk[kj + d] += dscore * q[qi + d];
                        }
                    }
                }
            }
        }
        self.query.backward(
            &cache.normalized,
            &cache.q,
            &mut dq,
            Some(&mut dnormalized),
            true,
        );
        self.key.backward(
            &cache.normalized,
            &cache.k,
            &mut dk,
            Some(&mut dnormalized),
            true,
        );
        self.value.backward(
            &cache.normalized,
            &cache.v,
            &mut dv,
            Some(&mut dnormalized),
            true,
        );
        fit(dx, rows * w);
        dx.iter_mut().for_each(|d| *d = 0.0);
        layer_norm_backward(&cache.normalized, &cache.inv_std_in, &dnormalized, w, dx);
    }
}

impl Module for ResidualSelfAttention {
    fn visit(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param)) {
        self.query.visit(&format!("{prefix}.query"), f);
        self.key.visit(&format!("{prefix}.key"), f);
        self.value.visit(&format!("{prefix}.value"), f);
        self.output.visit(&format!("{prefix}.output"), f);
    }
}

// ---------------------------------------------------------------------------------------------------------
// Diagonal Gaussian with a state-independent learned log-std (`docs/algorithms.md` §2.8)

/// Added in the log-prob's denominators and logs (`docs/algorithms.md` §2.8).
pub const GAUSSIAN_EPS: f32 = 1e-7;
const HALF_LOG_TAU: f32 = 0.918_938_5; // 0.5 · ln(2π)

#[derive(Clone, Debug)]
pub struct GaussianHead {
    pub mean: Dense,
    pub log_std: Param,
}

impl GaussianHead {
    pub fn new(inputs: usize, actions: usize, rng: &mut ChaCha8Rng) -> GaussianHead {
        GaussianHead {
            mean: Dense::new(
                inputs,
                actions,
                Activation::Identity,
                Init::KaimingNormal(0.2),
                rng,
            ),
            log_std: Param::zeros(vec![actions]),
        }
    }
    pub fn actions(&self) -> usize {
        self.mean.outputs
    }
}

/// Per-dimension log-prob of `a` under N(mu, sigma²) as ML-Agents computes it.
#[inline]
pub fn gaussian_log_prob(a: f32, mu: f32, log_std: f32) -> f32 {
    let sigma = log_std.exp();
    -(a - mu) * (a - mu) / (2.0 * sigma * sigma + GAUSSIAN_EPS)
        - (sigma + GAUSSIAN_EPS).ln()
        - HALF_LOG_TAU
}

/// Gradients of [`gaussian_log_prob`] with respect to (mu, log_std).
#[inline]
pub fn gaussian_log_prob_grad(a: f32, mu: f32, log_std: f32) -> (f32, f32) {
    let sigma = log_std.exp();
    let denom = 2.0 * sigma * sigma + GAUSSIAN_EPS;
    let diff = a - mu;
    let dmu = 2.0 * diff / denom;
    // d/dlogσ of −diff²/denom = diff² · 4σ² / denom²; of −ln(σ+eps) = −σ/(σ+eps).
    let dlog = diff * diff * 4.0 * sigma * sigma / (denom * denom) - sigma / (sigma + GAUSSIAN_EPS);
    (dmu, dlog)
}

/// Entropy of one dimension, `0.5 · ln(2πe·σ² + 1e-7)`, and its derivative in log σ.
#[inline]
pub fn gaussian_entropy(log_std: f32) -> (f32, f32) {
    let two_pi_e = std::f32::consts::TAU * std::f32::consts::E;
    let s2 = (2.0 * log_std).exp();
    let inner = two_pi_e * s2 + GAUSSIAN_EPS;
    (0.5 * inner.ln(), two_pi_e * s2 / inner)
}

// ---------------------------------------------------------------------------------------------------------
// Adam (PyTorch defaults)

pub const ADAM_BETA1: f32 = 0.9;
pub const ADAM_BETA2: f32 = 0.999;
pub const ADAM_EPS: f32 = 1e-8;

/// Adam over the parameters of one or more modules, visited in a fixed order.
#[derive(Clone, Debug, Default)]
pub struct Adam {
    pub step: u64,
    pub first: Vec<Vec<f32>>,
    pub second: Vec<Vec<f32>>,
}

impl Adam {
    /// One step with learning rate `lr` over every parameter of `modules`, then zeroes the gradients.
    pub fn update(&mut self, modules: &mut [&mut dyn Module], lr: f32) {
        self.step += 1;
        let bias1 = 1.0 - ADAM_BETA1.powi(self.step as i32);
        let bias2 = 1.0 - ADAM_BETA2.powi(self.step as i32);
        let mut index = 0;
        for module in modules.iter_mut() {
            module.visit("", &mut |_, p| {
                if self.first.len() <= index {
                    self.first.push(vec![0.0; p.value.len()]);
                    self.second.push(vec![0.0; p.value.len()]);
                }
                let (m, v) = (&mut self.first[index], &mut self.second[index]);
                for i in 0..p.value.len() {
                    let g = p.grad[i];
                    m[i] = ADAM_BETA1 * m[i] + (1.0 - ADAM_BETA1) * g;
                    v[i] = ADAM_BETA2 * v[i] + (1.0 - ADAM_BETA2) * g * g;
                    let m_hat = m[i] / bias1;
                    let v_hat = v[i] / bias2;
                    p.value[i] -= lr * m_hat / (v_hat.sqrt() + ADAM_EPS);
                    p.grad[i] = 0.0;
                }
                index += 1;
            });
        }
    }
}

/// Adds `other`'s gradients into `target`'s (the same architecture): data-parallel reduction.
pub fn add_gradients(target: &mut dyn Module, other: &mut dyn Module) {
    let mut grads: Vec<Vec<f32>> = Vec::new();
    other.visit("", &mut |_, p| grads.push(std::mem::take(&mut p.grad)));
    let mut index = 0;
    target.visit("", &mut |_, p| {
        for (a, b) in p.grad.iter_mut().zip(&grads[index]) {
            *a += b;
        }
        index += 1;
    });
    let mut index = 0;
    other.visit("", &mut |_, p| {
        p.grad = std::mem::take(&mut grads[index]);
        index += 1;
    });
}
