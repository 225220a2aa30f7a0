//! The training form of the lateral and stream fusions, `conv1×1(ReLU(cat[a, b]))` with no
//! bias: one differentiable op with its own CPU forward and backward, in place of candle's
//! concatenation, ReLU and convolution (and, backward, the ReLU's comparison and product and
//! the concatenation's narrowed, zero-padded gradients).
//!
//! Forward, per image: `ReLU(cat[a, b])` into a reused buffer `[Ca + Cb, H·W]`, one GEMM with
//! the weight `[O, Ca + Cb]`. Backward: `∂w += g · catᵀ`, and `wᵀ · g` split into the two
//! inputs' gradients, each masked where its input is not positive.

use crate::nn::kernels::cpu_data::{f32s, storage_f32s};
use crate::nn::kernels::gemm::{sgemm, Mat};
use crate::nn::kernels::scratch::with_scratch;
use crate::threads::kernel_threads;
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};

/// `conv1×1(ReLU(cat[a, b], dim 1))` without bias: `a [N, Ca, H, W]`, `b [N, Cb, H, W]`,
/// `w [O, Ca + Cb, 1, 1]` → `[N, O, H, W]`, differentiable in all three.
pub fn relu_cat_pointwise(a: &Tensor, b: &Tensor, w: &Tensor) -> Result<Tensor> {
    a.contiguous()?
        .apply_op3(&b.contiguous()?, &w.contiguous()?, ReluCatPointwise)
}

#[derive(Debug, Clone, Copy)]
struct ReluCatPointwise;

#[derive(Debug, Clone, Copy)]
struct Geometry {
    n: usize,
    ca: usize,
    cb: usize,
    hw: usize,
    o: usize,
}

impl Geometry {
    fn new(a: &[usize], b: &[usize], w: &[usize]) -> Result<Self> {
        let (&[n, ca, h, wd], &[nb, cb, hb, wb], &[o, ci, 1, 1]) = (a, b, w) else {
            candle_core::bail!("fusion: inputs {a:?}, {b:?} and 1×1 weight {w:?} do not fit");
        };
        if (n, h, wd) != (nb, hb, wb) || ci != ca + cb {
            candle_core::bail!("fusion: inputs {a:?}, {b:?} and 1×1 weight {w:?} do not fit");
        }
        Ok(Self {
            n,
            ca,
            cb,
            hw: h * wd,
            o,
        })
    }

    fn c(&self) -> usize {
        self.ca + self.cb
    }

    /// `ReLU(cat[a_i, b_i])` of image `i` into `dst [Ca + Cb, H·W]`.
    fn relu_cat(&self, a: &[f32], b: &[f32], i: usize, dst: &mut [f32]) {
        let (na, nb) = (self.ca * self.hw, self.cb * self.hw);
        let (da, db) = dst[..na + nb].split_at_mut(na);
        for (d, &v) in da.iter_mut().zip(&a[i * na..][..na]) {
            *d = v.max(0.0);
        }
        for (d, &v) in db.iter_mut().zip(&b[i * nb..][..nb]) {
            *d = v.max(0.0);
        }
    }
}

impl CustomOp3 for ReluCatPointwise {
    fn name(&self) -> &'static str {
        "cliport-relu-cat-pointwise"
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
        let g = Geometry::new(l1.dims(), l2.dims(), l3.dims())?;
        let (a, b, w) = (f32s(s1, l1)?, f32s(s2, l2)?, f32s(s3, l3)?);
        let mut out = vec![0f32; g.n * g.o * g.hw];
        let wm = Mat::rows(w, g.o, g.c());
        with_scratch(g.c() * g.hw, |cat| {
            for (i, y) in out.chunks_mut(g.o * g.hw).enumerate() {
                g.relu_cat(a, b, i, cat);
                sgemm(y, wm, Mat::rows(cat, g.c(), g.hw), false, kernel_threads());
            }
        });
        let (_, _, h, wd) = l1.shape().dims4()?;
        Ok((CpuStorage::F32(out), Shape::from((g.n, g.o, h, wd))))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = Geometry::new(a.dims(), b.dims(), w.dims())?;
        let (a_c, b_c, w_c, g_c) = (
            a.contiguous()?,
            b.contiguous()?,
            w.contiguous()?,
            grad.contiguous()?,
        );
        let (as_, al) = a_c.storage_and_layout();
        let (bs, bl) = b_c.storage_and_layout();
        let (ws, wl) = w_c.storage_and_layout();
        let (gs, gl) = g_c.storage_and_layout();
        let (av, bv) = (storage_f32s(&as_, al)?, storage_f32s(&bs, bl)?);
        let (wv, gv) = (storage_f32s(&ws, wl)?, storage_f32s(&gs, gl)?);
        let (want_a, want_b) = (a.track_op(), b.track_op());
        let (na, nb) = (g.ca * g.hw, g.cb * g.hw);
        let mut gw = vec![0f32; g.o * g.c()];
        let mut ga = if want_a {
            vec![0f32; av.len()]
        } else {
            Vec::new()
        };
        let mut gb = if want_b {
            vec![0f32; bv.len()]
        } else {
            Vec::new()
        };
        let wm = Mat::rows(wv, g.o, g.c());
        with_scratch(g.c() * g.hw, |cat| {
            for i in 0..g.n {
                let gmat = Mat::rows(&gv[i * g.o * g.hw..][..g.o * g.hw], g.o, g.hw);
                g.relu_cat(av, bv, i, cat);
                sgemm(
                    &mut gw,
                    gmat,
                    Mat::rows(cat, g.c(), g.hw).t(),
                    true,
                    kernel_threads(),
                );
                if !(want_a || want_b) {
                    continue;
                }
                // The buffer is free again: it receives wᵀ · g, then goes to the inputs.
                sgemm(cat, wm.t(), gmat, false, kernel_threads());
                let (ca, cb) = cat.split_at(na);
                if want_a {
                    let (src, dst) = (&av[i * na..][..na], &mut ga[i * na..][..na]);
                    for ((d, &x), &v) in dst.iter_mut().zip(src).zip(ca) {
                        *d = if x > 0.0 { v } else { 0.0 };
                    }
                }
                if want_b {
                    let (src, dst) = (&bv[i * nb..][..nb], &mut gb[i * nb..][..nb]);
                    for ((d, &x), &v) in dst.iter_mut().zip(src).zip(&cb[..nb]) {
                        *d = if x > 0.0 { v } else { 0.0 };
                    }
                }
            }
        });
        let grad_of = |v: Vec<f32>, t: &Tensor, want: bool| -> Result<Option<Tensor>> {
            Ok(if want {
                Some(Tensor::from_vec(v, t.shape(), t.device())?)
            } else {
                None
            })
        };
        Ok((
            grad_of(ga, a, want_a)?,
            grad_of(gb, b, want_b)?,
            Some(Tensor::from_vec(gw, w.shape(), w.device())?),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::compare::{assert_same_value_and_gradients, formula_values as values};
    use candle_core::{Device, Var};

    fn var(shape: &[usize], seed: u64) -> Var {
        Var::from_vec(values(shape, seed), shape, &Device::Cpu).unwrap()
    }

    /// The fused op against candle's `cat`, `relu` and 1×1 `conv2d`, in value and in the
    /// gradients of both inputs and the weight.
    #[test]
    fn fused_fusion_equals_candle_in_value_and_gradient() {
        for &(n, ca, cb, h, w, o) in &[(1, 3, 2, 4, 5, 4), (3, 2, 5, 3, 3, 2), (2, 1, 1, 1, 1, 3)] {
            let (a, b) = (var(&[n, ca, h, w], 1), var(&[n, cb, h, w], 2));
            let wt = var(&[o, ca + cb, 1, 1], 3);
            let ours = relu_cat_pointwise(a.as_tensor(), b.as_tensor(), wt.as_tensor()).unwrap();
            let theirs = Tensor::cat(&[a.as_tensor(), b.as_tensor()], 1)
                .unwrap()
                .relu()
                .unwrap()
                .conv2d(wt.as_tensor(), 0, 1, 1, 1)
                .unwrap();
            let case = format!("n{n} ca{ca} cb{cb} o{o}");
            let vars = [("a", &a), ("b", &b), ("w", &wt)];
            assert_same_value_and_gradients(&case, &ours, &theirs, 4, &vars);
        }
    }

    #[test]
    fn an_untracked_input_gets_no_gradient_and_bad_shapes_are_errors() {
        let dev = Device::Cpu;
        let a = Tensor::from_vec(values(&[1, 2, 3, 3], 1), (1, 2, 3, 3), &dev).unwrap();
        let b = var(&[1, 2, 3, 3], 2);
        let wt = var(&[2, 4, 1, 1], 3);
        let y = relu_cat_pointwise(&a, b.as_tensor(), wt.as_tensor()).unwrap();
        let g = y.sum_all().unwrap().backward().unwrap();
        assert!(g.get(&a).is_none() && g.get(b.as_tensor()).is_some());
        let short = Tensor::zeros((1, 2, 3, 2), candle_core::DType::F32, &dev).unwrap();
        assert!(relu_cat_pointwise(&a, &short, wt.as_tensor()).is_err());
        let w3 = Tensor::zeros((2, 3, 1, 1), candle_core::DType::F32, &dev).unwrap();
        assert!(relu_cat_pointwise(&a, b.as_tensor(), &w3).is_err());
    }
}
