//! The training convolution: one differentiable op for `relu?(conv2d(x, w) + bias)` with its
//! own CPU forward and backward, in place of candle's op-by-op graph (padding, nine shifted
//! copies, concatenation, matrix product, broadcast bias, ReLU — and in the backward nine
//! zero-filled full-size gradients of the shifted copies, summed).
//!
//! Forward, per image: im2col of the input into a reused buffer (`[C·k·k, Ho·Wo]`, skipped for
//! a plain 1×1), one GEMM with the weight matrix `[O, C·k·k]`, bias and ReLU in one pass over
//! the output. Backward, per image, with the upstream gradient masked by the ReLU:
//! `∂w += g · colsᵀ`, `∂b += Σ g`, `∂x = col2im(wᵀ · g)` (only when `x` needs it).
//!
//! Faster paths where they apply: the direct kernels for narrow layers ([`crate::nn::kernels::direct`]; a
//! 1×1 layer of a few channels has its whole backward in one pass of them), the
//! stacked shifted products for stride-1 3×3 layers ([`crate::nn::kernels::shifted`]), and small images side
//! by side in one product. What the forward rearranged (column matrices, padded copies, the
//! stack) is kept for the backward's `∂w`.

use crate::nn::kernels::cpu_data::{f32s, storage_f32s};
use crate::nn::kernels::direct;
use crate::nn::kernels::gemm::{sgemm, Mat};
use crate::nn::kernels::im2col::Columns;
use crate::nn::kernels::scratch::{output_buffer, with_scratch};
use crate::nn::kernels::shifted::{self, Stack};
use crate::nn::plan::{self, Algorithm, ConvShape, Mode};
use crate::threads::kernel_threads;
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use std::sync::Mutex;

/// `relu?(conv2d(x, w, stride, padding) + bias)`: `x [B, C, H, W]`, `w [O, C, k, k]`,
/// `bias [O]` → `[B, O, Ho, Wo]`, differentiable in all three.
pub fn conv2d_fused(
    x: &Tensor,
    w: &Tensor,
    bias: &Tensor,
    stride: usize,
    padding: usize,
    relu: bool,
) -> Result<Tensor> {
    apply(x, w, bias, ConvOp::new(stride, padding, relu))
}

/// `op` on contiguous copies (where needed) of its three inputs.
fn apply(x: &Tensor, w: &Tensor, third: &Tensor, op: ConvOp) -> Result<Tensor> {
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &third.contiguous()?, op)
}

/// [`conv2d_fused`] of the channel concatenation `cat[frozen, x]` (a decoder's skip connection
/// from the frozen CLIP, then its own features). When `frozen` tracks no gradient, the
/// backward computes `∂x` only for `x`'s channels: the product and col2im of the skip's
/// channels are skipped, and their part of the concatenation's gradient is zero.
pub fn conv2d_fused_after_frozen(
    frozen: &Tensor,
    x: &Tensor,
    w: &Tensor,
    bias: &Tensor,
    stride: usize,
    padding: usize,
    relu: bool,
) -> Result<Tensor> {
    let op = ConvOp {
        frozen: if frozen.track_op() { 0 } else { frozen.dim(1)? },
        ..ConvOp::new(stride, padding, relu)
    };
    apply(&Tensor::cat(&[frozen, x], 1)?, w, bias, op)
}

/// `relu?(conv2d(x, w, stride, padding) + r)` for a bias-less convolution closing a residual
/// block: `r [B, O, Ho, Wo]` (the shortcut) is added before the ReLU, in the same pass.
/// Differentiable in `x`, `w` and `r`.
pub fn conv2d_fused_residual(
    x: &Tensor,
    w: &Tensor,
    r: &Tensor,
    stride: usize,
    padding: usize,
    relu: bool,
) -> Result<Tensor> {
    let op = ConvOp {
        residual: true,
        ..ConvOp::new(stride, padding, relu)
    };
    apply(x, w, r, op)
}

/// Images with fewer output pixels than this share matrix products
/// ([`Geometry::images_per_product`]).
const SIDE_BY_SIDE_BELOW: usize = 256;

#[derive(Debug)]
struct ConvOp {
    stride: usize,
    padding: usize,
    relu: bool,
    /// The third input is a residual `[B, O, Ho, Wo]` added to the output, not a bias `[O]`.
    residual: bool,
    /// Leading input channels that need no gradient: their part of `∂x` is left zero.
    frozen: usize,
    /// The input as the forward rearranged it, kept for the backward's `∂w` instead of a
    /// second copy: small images' column matrices (`[C·k·k, G·Ho·Wo]` per product, one
    /// product after another), the direct kernels' padded images (one after another, up to
    /// [`KEEP_UP_TO`] values), or the batch stacked for the shifted products
    /// ([`Stack::stack`]). Empty until the forward, and after the backward.
    saved: Mutex<Vec<f32>>,
}

/// The most values of padded images a direct-kernel layer keeps from its forward for its
/// backward (64 MB); a larger batch pads its images again in the backward.
const KEEP_UP_TO: usize = 16 << 20;

impl ConvOp {
    /// A convolution with a bias, no frozen channels, nothing kept yet.
    fn new(stride: usize, padding: usize, relu: bool) -> Self {
        Self {
            stride,
            padding,
            relu,
            residual: false,
            frozen: 0,
            saved: Mutex::default(),
        }
    }

    /// The forward's rearranged input when it holds `len` values (else `None`: built anew).
    fn take_saved(&self, len: usize) -> Option<Vec<f32>> {
        let mut saved = self.saved.lock().ok()?;
        let kept = (saved.len() == len).then(|| std::mem::take(&mut *saved));
        #[cfg(test)]
        if kept.is_none() {
            tests::REBUILT.with(|n| n.set(n.get() + 1));
        }
        kept
    }

    fn keep(&self, values: Vec<f32>) {
        if let Ok(mut saved) = self.saved.lock() {
            *saved = values;
        }
    }
}

/// Values of each image's padded copy the direct kernels keep from the forward for the
/// backward: none without them, when the input is read in place, or above [`KEEP_UP_TO`].
fn keep_per_image(direct: &Option<direct::Shape>, b: usize) -> usize {
    match direct {
        Some(d) if direct::padded_input_len(d) * b <= KEEP_UP_TO => direct::padded_input_len(d),
        _ => 0,
    }
}

/// Sizes of one convolution.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    b: usize,
    c: usize,
    h: usize,
    w: usize,
    o: usize,
    k: usize,
    s: usize,
    p: usize,
    ho: usize,
    wo: usize,
}

impl Geometry {
    fn new(x: &[usize], w: &[usize], s: usize, p: usize) -> Result<Self> {
        let (&[b, c, h, wd], &[o, ci, k, k2]) = (x, w) else {
            candle_core::bail!("conv: input {x:?} and weight {w:?} must both have 4 dimensions");
        };
        if ci != c || k != k2 || s == 0 || h + 2 * p < k || wd + 2 * p < k {
            candle_core::bail!(
                "conv: input {x:?} does not fit weight {w:?} (stride {s}, padding {p})"
            );
        }
        Ok(Self {
            b,
            c,
            h,
            w: wd,
            o,
            k,
            s,
            p,
            ho: (h + 2 * p - k) / s + 1,
            wo: (wd + 2 * p - k) / s + 1,
        })
    }

    fn kk(&self) -> usize {
        self.c * self.k * self.k
    }

    /// The kernel [`plan::conv_algorithm`] picks for this training convolution.
    fn algorithm(&self) -> Algorithm {
        let shape = ConvShape {
            b: self.b,
            c: self.c,
            h: self.h,
            w: self.w,
            o: self.o,
            k: self.k,
            s: self.s,
            p: self.p,
        };
        plan::conv_algorithm(shape, kernel_threads(), Mode::Training)
    }

    fn npix(&self) -> usize {
        self.ho * self.wo
    }

    /// The direct kernels' sizes, where they serve this convolution ([`direct::applies`]).
    fn direct(&self) -> Option<direct::Shape> {
        (self.algorithm() == Algorithm::Direct).then_some(direct::Shape {
            c: self.c,
            h: self.h,
            w: self.w,
            o: self.o,
            k: self.k,
            p: self.p,
            s: self.s,
        })
    }

    /// Images per matrix product: one for large images; for small ones (the deep layers of
    /// the query crops, 1–16 pixels each) enough side by side to give the product ≥ 256
    /// columns, since a product a few columns wide runs at a fraction of the GEMM's speed.
    fn images_per_product(&self) -> usize {
        let n = self.npix().max(1);
        if n >= SIDE_BY_SIDE_BELOW {
            1
        } else {
            SIDE_BY_SIDE_BELOW.div_ceil(n).min(self.b).max(1)
        }
    }

    /// The column matrices of this convolution's images ([`Columns`]).
    fn columns(&self) -> Columns {
        Columns::new(self.c, self.h, self.w, self.k, self.s, self.p)
    }

    /// The column matrix `[C·k·k, G·Ho·Wo]` of images `i0 .. i0+G` side by side
    /// ([`Columns::images`]).
    fn cols_side_by_side(
        &self,
        x: &[f32],
        imgs: (usize, usize),
        cols: &mut [f32],
        table: Option<&[i32]>,
    ) {
        self.columns().images(x, imgs, cols, table)
    }

    /// [`Columns::tap_table`].
    fn tap_table(&self) -> Option<Vec<i32>> {
        self.columns().tap_table()
    }

    /// Adds the column-matrix gradient `gcols [C·k·k, Ho·Wo]` back onto one image's gradient
    /// ([`Columns::col2im`]).
    fn col2im(&self, gcols: &[f32], img: &mut [f32]) {
        self.columns().col2im(gcols, img)
    }

    /// [`Columns::col2im_images`].
    fn col2im_side_by_side(
        &self,
        gcols: &[f32],
        imgs: usize,
        images: &mut [f32],
        at: (usize, usize),
        table: &[i32],
    ) {
        self.columns().col2im_images(gcols, imgs, images, at, table)
    }

    /// [`Columns::col2im_at`].
    fn col2im_at(&self, gcols: &[f32], stride: usize, off: usize, img: &mut [f32]) {
        self.columns().col2im_at(gcols, stride, off, img)
    }

    /// The stacked shifted products' sizes, where they serve this convolution (not one the
    /// direct kernels take): [`shifted::applies`].
    fn stacked(&self, direct: bool) -> Option<Stack> {
        (!direct && self.algorithm() == Algorithm::Shifted).then_some(Stack {
            b: self.b,
            h: self.h,
            w: self.w,
        })
    }

    /// Whether the backward is [`direct::pointwise_backward`]: a 1×1 layer of a few
    /// channels over images the direct kernels take (smaller ones go side by side through
    /// one product instead of a call per image).
    fn pointwise(&self) -> bool {
        self.direct().is_some() && direct::pointwise_applies(self.c, self.o, self.k, self.s, self.p)
    }

    /// A 1×1, stride-1, unpadded convolution reads the image itself as its column matrix.
    fn plain(&self) -> bool {
        self.k == 1 && self.s == 1 && self.p == 0
    }

    /// One image's `∂x += col2im(wᵀ·g)`, with `cols [C·k·k, Ho·Wo]` as the product's buffer.
    fn input_grad_through(&self, cols: &mut [f32], w: Mat, g: Mat, gx: &mut [f32]) {
        sgemm(cols, w.t(), g, false, kernel_threads());
        self.col2im(cols, gx);
    }
}

/// The upstream gradient `g` where the ReLU's output `y` is positive, else 0, for rows of `n`
/// values (image by image, channel by channel); and, when `sums` is not empty (one value per
/// channel), each row's [`lane_sum`] of the masked values added to its channel's.
fn masked_gradient(g: &[f32], y: &[f32], n: usize, sums: &mut [f32]) -> Vec<f32> {
    // Every value is written below.
    // SAFETY: every value is written below before any is read.
    let mut out = unsafe { output_buffer(g.len()) };
    let mask = |d: f32, y: f32| if y > 0.0 { d } else { 0.0 };
    for (k, ((grow, yrow), orow)) in g
        .chunks(n)
        .zip(y.chunks(n))
        .zip(out.chunks_mut(n))
        .enumerate()
    {
        let mut lanes = [0f32; 8];
        let (mut gc, mut yc, mut oc) = (
            grow.chunks_exact(8),
            yrow.chunks_exact(8),
            orow.chunks_exact_mut(8),
        );
        for ((gs, ys), os) in (&mut gc).zip(&mut yc).zip(&mut oc) {
            for l in 0..8 {
                os[l] = mask(gs[l], ys[l]);
                lanes[l] += os[l];
            }
        }
        let mut tail = 0f32;
        for ((&d, &v), o) in gc
            .remainder()
            .iter()
            .zip(yc.remainder())
            .zip(oc.into_remainder())
        {
            *o = mask(d, v);
            tail += *o;
        }
        if !sums.is_empty() {
            let c = k % sums.len();
            sums[c] += lanes.iter().sum::<f32>() + tail;
        }
    }
    out
}

/// `Σ row`, in 8 interleaved partial sums (which vectorise; a plain left-to-right sum waits
/// on each add in turn), added up at the end.
fn lane_sum(row: &[f32]) -> f32 {
    let mut lanes = [0f32; 8];
    let chunks = row.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for (l, v) in lanes.iter_mut().zip(c) {
            *l += v;
        }
    }
    lanes.iter().sum::<f32>() + tail
}

impl CustomOp3 for ConvOp {
    fn name(&self) -> &'static str {
        "cliport-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = Geometry::new(l1.dims(), l2.dims(), self.stride, self.padding)?;
        let (x, w, third) = (f32s(s1, l1)?, f32s(s2, l2)?, f32s(s3, l3)?);
        let (n, kk) = (g.npix(), g.kk());
        let want = if self.residual { g.b * g.o * n } else { g.o };
        if third.len() != want {
            let what = if self.residual { "residual" } else { "bias" };
            candle_core::bail!("conv: the {what} has {} values, not {want}", third.len());
        }
        // Every value is written below: by the direct kernel, a GEMM or the side-by-side copy.
        // SAFETY: every value is written below before any is read.
        let mut out = unsafe { output_buffer(g.b * g.o * n) };
        let wm = Mat::rows(w, g.o, kk);
        // The direct kernels' weights, packed once for every image.
        let direct = g.direct().map(|d| (d, direct::pack(&d, w)));
        let side = g.images_per_product();
        let table = g.tap_table();
        // The one-pass 1×1 backward reads the input itself.
        let keep_len = if g.pointwise() {
            0
        } else {
            keep_per_image(&direct.as_ref().map(|(d, _)| *d), g.b)
        };
        // Every value is written by the kernels' copies.
        // SAFETY: every value is written below before any is read.
        let mut kept = unsafe { output_buffer(keep_len * g.b) };
        let stacked = g.stacked(direct.is_some());
        if let Some(st) = stacked {
            // The sums, for the bias or residual and the ReLU below; the stack is kept for ∂w.
            let sx = st.stack(x, g.c, 0);
            with_scratch(g.o * st.n(), |big| {
                st.products(big, |t| shifted::tap_weights(w, g.o, g.c, t), &sx);
                st.unstack(big, g.o, 0, &mut out);
            });
            self.keep(sx);
        } else if direct.is_none() && side > 1 {
            // Every value is written by the copies into column matrices.
            // SAFETY: every value is written below before any is read.
            let mut all_cols = unsafe { output_buffer(kk * g.b * n) };
            for i0 in (0..g.b).step_by(side) {
                let imgs = side.min(g.b - i0);
                let wide = imgs * n;
                let cols = &mut all_cols[kk * i0 * n..][..kk * wide];
                with_scratch(g.o * wide, |prod| {
                    g.cols_side_by_side(x, (i0, imgs), cols, table.as_deref());
                    sgemm(prod, wm, Mat::rows(cols, kk, wide), false, kernel_threads());
                    for j in 0..imgs {
                        let y = &mut out[(i0 + j) * g.o * n..][..g.o * n];
                        for (oc, row) in y.chunks_mut(n).enumerate() {
                            row.copy_from_slice(&prod[oc * wide + j * n..][..n]);
                        }
                    }
                });
            }
            self.keep(all_cols);
        }
        for (i, (img, y)) in x
            .chunks(g.c * g.h * g.w)
            .zip(out.chunks_mut(g.o * n))
            .enumerate()
        {
            if let Some((d, packed)) = &direct {
                // Bias or residual, and the ReLU, in the kernel's store.
                let epilogue = if self.residual {
                    direct::Epilogue::Residual(&third[i * g.o * n..][..g.o * n], self.relu)
                } else {
                    direct::Epilogue::Bias(third, self.relu)
                };
                if keep_len > 0 {
                    let kept = &mut kept[i * keep_len..][..keep_len];
                    direct::forward_keeping(d, img, packed, epilogue, y, kept);
                } else {
                    direct::forward(d, img, packed, epilogue, y);
                }
                continue;
            } else if stacked.is_some() || side > 1 {
                // Computed by the stacked or side-by-side products above.
            } else if g.plain() {
                sgemm(y, wm, Mat::rows(img, kk, n), false, kernel_threads());
            } else {
                with_scratch(kk * n, |cols| {
                    g.columns().image(img, cols);
                    sgemm(y, wm, Mat::rows(cols, kk, n), false, kernel_threads());
                });
            }
            let relu = |v: f32| if self.relu { v.max(0.0) } else { v };
            if self.residual {
                let r = &third[i * g.o * n..][..g.o * n];
                y.iter_mut().zip(r).for_each(|(v, &r)| *v = relu(*v + r));
            } else {
                for (row, &b) in y.chunks_mut(n).zip(third) {
                    row.iter_mut().for_each(|v| *v = relu(*v + b));
                }
            }
        }
        if keep_len > 0 {
            self.keep(kept);
        }
        Ok((CpuStorage::F32(out), Shape::from((g.b, g.o, g.ho, g.wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        third: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = Geometry::new(x.dims(), w.dims(), self.stride, self.padding)?;
        let (n, kk) = (g.npix(), g.kk());
        let (x_c, w_c, grad_c) = (x.contiguous()?, w.contiguous()?, grad.contiguous()?);
        let (xs, xl) = x_c.storage_and_layout();
        let (ws, wl) = w_c.storage_and_layout();
        let (gs, gl) = grad_c.storage_and_layout();
        let (xv, wv, gv) = (
            storage_f32s(&xs, xl)?,
            storage_f32s(&ws, wl)?,
            storage_f32s(&gs, gl)?,
        );
        // The output is relu(z): no gradient where it is 0. The bias gradient (a layer with a
        // trainable bias) is the sum of each channel's masked gradient, in the same pass.
        let want_bias = !self.residual && third.track_op();
        let mut gb = vec![0f32; if want_bias { g.o } else { 0 }];
        let want_x = x.track_op();
        if g.pointwise() {
            return self.pointwise_bwd(&g, (x, xv), (w, wv), third, res, gv, gb);
        }
        let masked: Option<Vec<f32>> = if self.relu {
            let res_c = res.contiguous()?;
            let (rs, rl) = res_c.storage_and_layout();
            let rv = storage_f32s(&rs, rl)?;
            Some(masked_gradient(gv, rv, n, &mut gb))
        } else {
            for (k, row) in gv.chunks(n).enumerate().filter(|_| want_bias) {
                gb[k % g.o] += lane_sum(row);
            }
            None
        };
        let gy: &[f32] = masked.as_deref().unwrap_or(gv);
        let mut gw = vec![0f32; g.o * kk];
        // ∂x is computed for the channels c0.. only (the leading `frozen` ones need none):
        // their own geometry, and their columns of the weight matrix.
        let (c0, hw) = (self.frozen.min(g.c), g.h * g.w);
        let gsub = Geometry { c: g.c - c0, ..g };
        let wsub = Mat {
            data: &wv[c0 * g.k * g.k..],
            rows: g.o,
            cols: gsub.kk(),
            row_stride: kk,
            col_stride: 1,
        };
        // The direct kernels give ∂w, and ∂x at stride 1 (a convolution of the gradient) and
        // at stride 2 (3×3, padding 1, with AVX-512F: each pixel gathers its parity's taps).
        let direct = g.direct().map(|d| {
            let packed = if !want_x {
                None
            } else if d.s == 1 {
                Some(direct::pack_for_input_grad(&d, wv))
            } else if direct::input_grad_stride2_applies(&d) {
                Some(direct::pack_for_input_grad_stride2(&d, wv))
            } else {
                None
            };
            (d, packed)
        });
        let direct_dx = direct.as_ref().is_some_and(|(_, p)| p.is_some());
        let keep_len = keep_per_image(&direct.as_ref().map(|(d, _)| *d), g.b);
        let kept = (keep_len > 0)
            .then(|| self.take_saved(keep_len * g.b))
            .flatten();
        // The direct kernel and the plain 1×1 products write every value of ∂x; col2im adds
        // into it.
        let stacked = g.stacked(direct.is_some());
        let mut gx = if !want_x {
            Vec::new()
        } else if direct_dx || g.plain() || stacked.is_some() {
            // SAFETY: every value is written below before any is read.
            unsafe { output_buffer(xv.len()) }
        } else {
            vec![0f32; xv.len()]
        };
        let side = g.images_per_product();
        let table = g.tap_table();
        if let Some(st) = stacked {
            let sx = self
                .take_saved(g.c * st.plane())
                .unwrap_or_else(|| st.stack(xv, g.c, 0));
            let sg = st.stack(gy, g.o, 0);
            st.weight_grad(&sg, &sx, &mut gw);
            if want_x {
                with_scratch((g.c - c0) * st.n(), |big| {
                    let wt = |t| shifted::input_grad_weights(wv, g.o, g.c, c0, t);
                    st.products(big, wt, &sg);
                    st.unstack(big, g.c, c0, &mut gx);
                });
                for img in gx.chunks_mut(g.c * hw) {
                    img[..c0 * hw].fill(0.0);
                }
            }
        } else if direct.is_none() && side > 1 {
            let chw = g.c * g.h * g.w;
            let mut saved = self.take_saved(kk * g.b * n);
            for i0 in (0..g.b).step_by(side) {
                let imgs = side.min(g.b - i0);
                let wide = imgs * n;
                let own = if saved.is_some() { 0 } else { kk * wide };
                with_scratch(own + g.o * wide, |buf| {
                    let (fresh, gm) = buf.split_at_mut(own);
                    let gm = &mut gm[..g.o * wide];
                    let cols: &mut [f32] = match saved.as_mut() {
                        Some(all) => &mut all[kk * i0 * n..][..kk * wide],
                        None => {
                            g.cols_side_by_side(xv, (i0, imgs), fresh, table.as_deref());
                            fresh
                        }
                    };
                    for j in 0..imgs {
                        let gyi = &gy[(i0 + j) * g.o * n..][..g.o * n];
                        for (oc, row) in gyi.chunks(n).enumerate() {
                            gm[oc * wide + j * n..][..n].copy_from_slice(row);
                        }
                    }
                    let gmat = Mat::rows(gm, g.o, wide);
                    let cmat = Mat::rows(cols, kk, wide).t();
                    sgemm(&mut gw, gmat, cmat, true, kernel_threads());
                    if want_x {
                        // The column matrix is free again: it receives wᵀ·g.
                        sgemm(cols, wsub.t(), gmat, false, kernel_threads());
                        if let (Some(t), false) = (table.as_deref(), g.plain()) {
                            let images = &mut gx[i0 * chw..][..imgs * chw];
                            gsub.col2im_side_by_side(cols, imgs, images, (chw, c0 * hw), t);
                        } else {
                            for j in 0..imgs {
                                let image = &mut gx[(i0 + j) * chw..][..chw];
                                let (frozen, gxi) = image.split_at_mut(c0 * hw);
                                if g.plain() {
                                    frozen.fill(0.0);
                                    for (r, dst) in gxi.chunks_mut(n).enumerate() {
                                        dst.copy_from_slice(&cols[r * wide + j * n..][..n]);
                                    }
                                } else {
                                    gsub.col2im_at(cols, wide, j * n, gxi);
                                }
                            }
                        }
                    }
                });
            }
        }
        for (i, (img, gyi)) in xv
            .chunks(g.c * g.h * g.w)
            .zip(gy.chunks(g.o * n))
            .enumerate()
        {
            if stacked.is_some() || (direct.is_none() && side > 1) {
                continue; // Products computed stacked or side by side above.
            }
            if let Some((d, packed)) = &direct {
                match &kept {
                    Some(all) => {
                        let kept = &all[i * keep_len..][..keep_len];
                        direct::weight_grad_kept(d, img, kept, gyi, &mut gw)
                    }
                    None => direct::weight_grad(d, img, gyi, &mut gw),
                }
                let chw = g.c * g.h * g.w;
                if let Some(packed) = packed {
                    // Every channel (the kernel's blocks), then the frozen ones cleared.
                    let gxi = &mut gx[i * chw..][..chw];
                    if d.s == 1 {
                        direct::input_grad(d, gyi, packed, gxi);
                    } else {
                        direct::input_grad_stride2(d, gyi, packed, gxi);
                    }
                    gxi[..c0 * hw].fill(0.0);
                } else if want_x {
                    // Stride 2 where the direct kernel does not serve: no im2col needed.
                    with_scratch(kk * n, |cols| {
                        let gmat = Mat::rows(gyi, g.o, n);
                        let gxi = &mut gx[i * chw + c0 * hw..][..gsub.c * hw];
                        gsub.input_grad_through(cols, wsub, gmat, gxi);
                    });
                }
                continue;
            }
            let gmat = Mat::rows(gyi, g.o, n);
            if g.plain() {
                sgemm(
                    &mut gw,
                    gmat,
                    Mat::rows(img, kk, n).t(),
                    true,
                    kernel_threads(),
                );
                if want_x {
                    let (frozen, gxi) = gx[i * kk * n..][..kk * n].split_at_mut(c0 * n);
                    frozen.fill(0.0);
                    sgemm(gxi, wsub.t(), gmat, false, kernel_threads());
                }
                continue;
            }
            with_scratch(kk * n, |cols| {
                g.columns().image(img, cols);
                sgemm(
                    &mut gw,
                    gmat,
                    Mat::rows(cols, kk, n).t(),
                    true,
                    kernel_threads(),
                );
                if want_x {
                    // The column buffer is free again.
                    let chw = g.c * g.h * g.w;
                    let gxi = &mut gx[i * chw + c0 * hw..][..gsub.c * hw];
                    gsub.input_grad_through(cols, wsub, gmat, gxi);
                }
            });
        }
        let gx = if want_x {
            Some(Tensor::from_vec(gx, x.shape(), x.device())?)
        } else {
            None
        };
        Ok((
            gx,
            Some(Tensor::from_vec(gw, w.shape(), w.device())?),
            // A constant bias (the zeros of a bias-less layer) needs no gradient; a residual's
            // is the (ReLU-masked) upstream gradient itself.
            if !third.track_op() {
                None
            } else if self.residual {
                // Moved, not copied: the masked gradient, or the upstream gradient itself.
                Some(match masked {
                    Some(m) => Tensor::from_vec(m, third.shape(), third.device())?,
                    None => grad_c.reshape(third.shape())?,
                })
            } else {
                // `want_bias`: the sums above.
                Some(Tensor::from_vec(gb, third.shape(), third.device())?)
            },
        ))
    }
}

impl ConvOp {
    /// The backward of a narrow 1×1 layer ([`Geometry::pointwise`]): one pass per image of
    /// [`direct::pointwise_backward`] (mask, `∂b` into `gb`, `∂w`, `∂x`).
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn pointwise_bwd(
        &self,
        g: &Geometry,
        (x, xv): (&Tensor, &[f32]),
        (w, wv): (&Tensor, &[f32]),
        third: &Tensor,
        res: &Tensor,
        gv: &[f32],
        mut gb: Vec<f32>,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (n, want_x) = (g.npix(), x.track_op());
        let res_c = res.contiguous()?;
        let (rs, rl) = res_c.storage_and_layout();
        let relu_out = if self.relu {
            Some(storage_f32s(&rs, rl)?)
        } else {
            None
        };
        let want_masked = self.residual && third.track_op();
        // Every value is written by the pass (the frozen channels' ∂x cleared after it).
        // SAFETY: every value is written below before any is read.
        let mut gx = unsafe { output_buffer(if want_x { xv.len() } else { 0 }) };
        // SAFETY: every value is written below before any is read.
        let mut masked = unsafe { output_buffer(if want_masked { gv.len() } else { 0 }) };
        let mut gw = vec![0f32; g.o * g.kk()];
        let (c0, cn, on) = (self.frozen.min(g.c), g.c * n, g.o * n);
        for i in 0..g.b {
            direct::pointwise_backward(
                g.c,
                g.o,
                direct::PointwiseImage {
                    n,
                    x: &xv[i * cn..][..cn],
                    w: wv,
                    g: &gv[i * on..][..on],
                    relu_out: relu_out.map(|y| &y[i * on..][..on]),
                    gx: want_x.then(|| &mut gx[i * cn..][..cn]),
                    masked: want_masked.then(|| &mut masked[i * on..][..on]),
                    gw: &mut gw,
                    gb: &mut gb,
                },
            );
            if want_x {
                gx[i * cn..][..c0 * n].fill(0.0);
            }
        }
        let third_grad = if !third.track_op() {
            None
        } else if self.residual {
            Some(Tensor::from_vec(masked, third.shape(), third.device())?)
        } else {
            Some(Tensor::from_vec(gb, third.shape(), third.device())?)
        };
        Ok((
            want_x
                .then(|| Tensor::from_vec(gx, x.shape(), x.device()))
                .transpose()?,
            Some(Tensor::from_vec(gw, w.shape(), w.device())?),
            third_grad,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::compare::{assert_same_value_and_gradients, formula_values as values_of};
    use candle_core::{Device, Var};

    thread_local! {
        /// Backward passes on this thread that found no kept input and built it anew.
        pub(super) static REBUILT: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    }

    /// Result and gradients (x, w, b) of the fused op against candle's op-by-op graph
    /// (`conv2d` + broadcast bias + ReLU), for a loss that weights every output differently.
    #[test]
    fn fused_conv_equals_candle_in_value_and_gradient() {
        let dev = Device::Cpu;
        for &(k, s, p, b, c, o, h, w, relu) in &[
            (3, 1, 1, 2, 5, 4, 9, 7, true),
            (3, 2, 1, 2, 5, 3, 9, 8, true),
            (3, 2, 1, 1, 4, 3, 10, 7, false),
            (1, 1, 0, 3, 6, 4, 5, 7, false),
            (1, 2, 0, 2, 5, 3, 9, 7, true),
            (3, 1, 1, 1, 1, 2, 3, 2, false),
            (1, 1, 1, 1, 3, 2, 4, 4, true),
            // 1×1 layers of at most 4 channels: the one-pass backward (where the CPU has
            // AVX-512F), planes of whole 16-pixel blocks and with a tail, with and without
            // ReLU.
            (1, 1, 0, 2, 3, 4, 6, 16, true),
            (1, 1, 0, 3, 1, 1, 5, 7, true),
            (1, 1, 0, 2, 4, 2, 3, 17, false),
            // Wider than the direct kernels take: im2col + GEMM, and the plain 1×1 product.
            (3, 1, 1, 2, 3, 20, 5, 6, true),
            (1, 1, 0, 2, 4, 17, 5, 6, false),
            // Stride-1 3×3 layers on larger images: the stacked shifted products.
            (3, 1, 1, 2, 3, 20, 16, 18, true),
            (3, 1, 1, 3, 17, 8, 20, 20, false),
            // Many small images: products side by side, in groups (the last one short).
            (3, 1, 1, 30, 3, 20, 4, 3, true),
            (1, 1, 0, 25, 4, 17, 3, 4, false),
            (3, 2, 1, 40, 2, 3, 5, 4, true),
            // The direct kernels: stride 1, and stride 2 (∂x by GEMM and col2im), with and
            // without ReLU.
            (3, 1, 1, 2, 3, 4, 5, 20, false),
            (3, 2, 1, 2, 4, 5, 9, 36, true),
            (3, 2, 1, 1, 3, 6, 6, 37, false),
        ] {
            let x = Var::from_vec(values_of(&[b, c, h, w], 1), (b, c, h, w), &dev).unwrap();
            let wt = Var::from_vec(values_of(&[o, c, k, k], 2), (o, c, k, k), &dev).unwrap();
            let bias = Var::from_vec(values_of(&[o], 3), o, &dev).unwrap();
            let ours =
                conv2d_fused(x.as_tensor(), wt.as_tensor(), bias.as_tensor(), s, p, relu).unwrap();
            // Stride s = the stride-1 result at every s-th row and column (candle's own
            // strided backward mis-sizes ∂x when (H + 2p − k) is not a multiple of s).
            let full = x.as_tensor().conv2d(wt.as_tensor(), p, 1, 1, 1).unwrap();
            let (_, _, fh, fw) = full.dims4().unwrap();
            let (ho, wo) = (fh.div_ceil(s), fw.div_ceil(s));
            let theirs = full
                .pad_with_zeros(2, 0, ho * s - fh)
                .unwrap()
                .pad_with_zeros(3, 0, wo * s - fw)
                .unwrap()
                .reshape((b, o, ho, s, wo, s))
                .unwrap()
                .narrow(3, 0, 1)
                .unwrap()
                .narrow(5, 0, 1)
                .unwrap()
                .reshape((b, o, ho, wo))
                .unwrap()
                .broadcast_add(&bias.as_tensor().reshape((1, o, 1, 1)).unwrap())
                .unwrap();
            let theirs = if relu { theirs.relu().unwrap() } else { theirs };
            let case = format!("k{k} s{s} p{p} b{b} relu {relu}");
            assert_same_value_and_gradients(
                &case,
                &ours,
                &theirs,
                4,
                &[("x", &x), ("w", &wt), ("b", &bias)],
            );
        }
    }

    /// The residual form against candle's `conv2d` + add (+ ReLU), in value and in the
    /// gradients of x, w and the residual.
    #[test]
    fn fused_residual_conv_equals_candle_in_value_and_gradient() {
        let dev = Device::Cpu;
        for &(k, p, b, c, o, h, w, relu) in &[
            (1, 0, 2, 5, 4, 6, 7, true),
            (3, 1, 2, 3, 4, 5, 6, false),
            (1, 0, 1, 4, 4, 3, 3, false),
            (1, 0, 2, 3, 2, 4, 20, true),
            (1, 0, 2, 4, 4, 5, 5, false),
            (3, 1, 2, 17, 20, 16, 16, true),
        ] {
            let x = Var::from_vec(values_of(&[b, c, h, w], 1), (b, c, h, w), &dev).unwrap();
            let wt = Var::from_vec(values_of(&[o, c, k, k], 2), (o, c, k, k), &dev).unwrap();
            let r = Var::from_vec(values_of(&[b, o, h, w], 5), (b, o, h, w), &dev).unwrap();
            let ours =
                conv2d_fused_residual(x.as_tensor(), wt.as_tensor(), r.as_tensor(), 1, p, relu)
                    .unwrap();
            let theirs = (x.as_tensor().conv2d(wt.as_tensor(), p, 1, 1, 1).unwrap()
                + r.as_tensor())
            .unwrap();
            let theirs = if relu { theirs.relu().unwrap() } else { theirs };
            let case = format!("k{k} b{b} relu {relu}");
            assert_same_value_and_gradients(
                &case,
                &ours,
                &theirs,
                4,
                &[("x", &x), ("w", &wt), ("r", &r)],
            );
        }
        // A residual of the wrong size is an error.
        let x = Tensor::zeros((1, 2, 3, 3), candle_core::DType::F32, &dev).unwrap();
        let wt = Var::from_vec(values_of(&[2, 2, 1, 1], 2), (2, 2, 1, 1), &dev).unwrap();
        let bad = Tensor::zeros((1, 2, 3, 2), candle_core::DType::F32, &dev).unwrap();
        assert!(conv2d_fused_residual(&x, wt.as_tensor(), &bad, 1, 0, true).is_err());
    }

    /// `conv(cat[skip, x]) + b` with an untracked skip, against candle's `cat` + `conv2d`: the
    /// same value and gradients of x, w and b on every path (side by side, per-image GEMM,
    /// plain 1×1, direct at stride 1 and 2), and no gradient for the skip.
    #[test]
    fn a_frozen_skip_gets_no_gradient_and_the_rest_equals_candle() {
        let dev = Device::Cpu;
        for &(k, s, p, b, cs, cx, o, h, w) in &[
            (3, 1, 1, 2, 3, 5, 20, 16, 17),
            (3, 1, 1, 30, 3, 4, 20, 4, 3),
            (1, 1, 0, 2, 2, 4, 17, 5, 6),
            (1, 1, 0, 2, 1, 3, 4, 5, 20),
            (3, 1, 1, 2, 1, 2, 4, 5, 20),
            (3, 2, 1, 2, 2, 2, 5, 9, 36),
        ] {
            let skip = Tensor::from_vec(values_of(&[b, cs, h, w], 7), (b, cs, h, w), &dev).unwrap();
            let x = Var::from_vec(values_of(&[b, cx, h, w], 1), (b, cx, h, w), &dev).unwrap();
            let c = cs + cx;
            let wt = Var::from_vec(values_of(&[o, c, k, k], 2), (o, c, k, k), &dev).unwrap();
            let bias = Var::from_vec(values_of(&[o], 3), o, &dev).unwrap();
            let ours = conv2d_fused_after_frozen(
                &skip,
                x.as_tensor(),
                wt.as_tensor(),
                bias.as_tensor(),
                s,
                p,
                false,
            )
            .unwrap();
            let cat = Tensor::cat(&[&skip, x.as_tensor()], 1).unwrap();
            let full = cat.conv2d(wt.as_tensor(), p, 1, 1, 1).unwrap();
            // Stride s: every s-th row and column of the stride-1 result.
            let (_, _, fh, fw) = full.dims4().unwrap();
            let rows: Vec<u32> = (0..fh as u32).step_by(s).collect();
            let cols: Vec<u32> = (0..fw as u32).step_by(s).collect();
            let pick = |t: &Tensor, d: usize, i: &[u32]| {
                t.index_select(&Tensor::new(i, &dev).unwrap(), d).unwrap()
            };
            let theirs = pick(&pick(&full, 2, &rows), 3, &cols)
                .broadcast_add(&bias.as_tensor().reshape((1, o, 1, 1)).unwrap())
                .unwrap();
            let case = format!("k{k} s{s} b{b} skip {cs} of {c}");
            assert_same_value_and_gradients(
                &case,
                &ours,
                &theirs,
                4,
                &[("x", &x), ("w", &wt), ("b", &bias)],
            );
            let g = ours.sum_all().unwrap().backward().unwrap();
            assert!(g.get(&skip).is_none(), "{case}: the skip got a gradient");
        }
    }

    #[test]
    fn an_untracked_input_gets_no_gradient_and_bad_shapes_are_errors() {
        let dev = Device::Cpu;
        let x = Tensor::from_vec(values_of(&[1, 2, 4, 4], 1), (1, 2, 4, 4), &dev).unwrap();
        let wt = Var::from_vec(values_of(&[3, 2, 3, 3], 2), (3, 2, 3, 3), &dev).unwrap();
        let bias = Tensor::zeros(3, candle_core::DType::F32, &dev).unwrap();
        let y = conv2d_fused(&x, wt.as_tensor(), &bias, 1, 1, true).unwrap();
        let g = y.sum_all().unwrap().backward().unwrap();
        assert!(g.get(&x).is_none());
        assert!(g.get(wt.as_tensor()).is_some());
        let bad = Tensor::zeros((1, 3, 4, 4), candle_core::DType::F32, &dev).unwrap();
        assert!(conv2d_fused(&bad, wt.as_tensor(), &bias, 1, 1, false).is_err());
    }

    /// The backward takes the input the forward rearranged (small images' column matrices,
    /// the direct kernels' padded images); a second backward of the same graph, which finds
    /// it taken, builds it anew, with the same gradients.
    #[test]
    fn a_second_backward_without_the_kept_input_gives_the_same_gradients() {
        let dev = Device::Cpu;
        for &(k, p, b, c, o, h, w) in &[
            (3, 1, 6, 3, 20, 4, 3),
            (1, 0, 5, 4, 17, 3, 4),
            (3, 1, 2, 3, 4, 5, 20),
            (3, 0, 2, 2, 5, 6, 19),
            (3, 1, 2, 3, 20, 16, 16),
        ] {
            let x = Var::from_vec(values_of(&[b, c, h, w], 1), (b, c, h, w), &dev).unwrap();
            let wt = Var::from_vec(values_of(&[o, c, k, k], 2), (o, c, k, k), &dev).unwrap();
            let bias = Var::from_vec(values_of(&[o], 3), o, &dev).unwrap();
            let y = conv2d_fused(x.as_tensor(), wt.as_tensor(), &bias, 1, p, true).unwrap();
            let loss = (y.sqr().unwrap().sum_all().unwrap() * 0.5).unwrap();
            REBUILT.with(|n| n.set(0));
            let first = loss.backward().unwrap();
            assert_eq!(
                REBUILT.with(|n| n.get()),
                0,
                "the first backward rebuilt its input"
            );
            let second = loss.backward().unwrap();
            assert_eq!(
                REBUILT.with(|n| n.get()),
                1,
                "the second backward found an input"
            );
            for v in [&x, &wt, &bias] {
                let a: Vec<f32> = first
                    .get(v)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap();
                let b: Vec<f32> = second
                    .get(v)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap();
                assert_eq!(a, b);
            }
        }
    }
}
