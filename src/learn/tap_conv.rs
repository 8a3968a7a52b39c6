//! The range net's convolutions for training: one matrix product per kernel
//! tap, so that autodiff's backward is matrix products too.
//!
//! burn-flex 0.22 runs a convolution's backward as further convolutions, the
//! weight gradient as one whose kernel is the whole output gradient. At the
//! range net's full-resolution level that took 10-20× the forward pass, and
//! most of a training step. Here a 3 × 3 convolution of an image with a zero
//! border, flattened to `[channels, pixels]`, is the sum over its nine taps of
//! `W_tap · X` shifted by the tap's offset in the flattened image: a shift is
//! a contiguous window of it (`narrow`), so the backward of each product is
//! two more products and the backward of the window a copy into place.
//! Outputs that the shift carries across a row's end land in the border
//! columns and are cut away. A stride of 2 reads the image's four phases
//! (even and odd rows × columns), where each tap is again a shift.
//!
//! The weights are burn's own [`Conv2d`] parameters, so a checkpoint, the
//! direct inference path ([`super::direct_conv`]) and the layer's shape stay
//! as they were; only the arithmetic's order differs (sums agree to float
//! rounding, `agrees_with_burns_conv2d_*` in the tests).

use burn::nn::conv::Conv2d;
use burn::nn::PaddingConfig2d;
use burn::tensor::Tensor;

/// `conv` applied to `x` (`[batch, channels, rows, cols]`): a 1 × 1
/// convolution, or a 3 × 3 one with a one-pixel zero border at stride 1 or 2
/// (rows and columns even at stride 2), as the range net builds them.
///
/// # Panics
/// On any other kernel, stride or padding: the net builds none.
pub fn forward(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let weight = conv.weight.val();
    let [cout, cin, kh, kw] = weight.dims();
    let stride = conv.stride;
    assert!(
        conv.dilation == [1, 1] && conv.groups == 1,
        "tap_conv: no dilation or groups in the range net"
    );
    let bordered = matches!(conv.padding, PaddingConfig2d::Explicit(1, 1, 1, 1));
    let y = match (kh, kw, stride, bordered) {
        (1, 1, [1, 1], false) => pointwise(x, weight.reshape([cout, cin])),
        (3, 3, [1, 1], true) | (3, 3, [2, 2], true) => three_by_three(x, weight, stride[0]),
        (kh, kw, stride, _) => panic!(
            "tap_conv: no {kh} × {kw} kernel at stride {stride:?} with padding {:?} in the range net",
            conv.padding
        ),
    };
    match &conv.bias {
        Some(bias) => y + bias.val().reshape([1, cout, 1, 1]),
        None => y,
    }
}

/// A 1 × 1 convolution: `[cout, cin] · [cin, batch · rows · cols]`.
fn pointwise(x: Tensor<4>, weight: Tensor<2>) -> Tensor<4> {
    let [b, cin, h, w] = x.dims();
    let cout = weight.dims()[0];
    let columns = x.swap_dims(0, 1).reshape([cin, b * h * w]);
    weight.matmul(columns).reshape([cout, b, h, w]).swap_dims(0, 1)
}

/// A 3 × 3 convolution with a one-pixel zero border, at `stride` 1 or 2.
fn three_by_three(x: Tensor<4>, weight: Tensor<4>, stride: usize) -> Tensor<4> {
    let [b, cin, h, w] = x.dims();
    let cout = weight.dims()[0];
    // Channel-major, with the border: [cin, b, h + 2, w + 2].
    let padded = x.swap_dims(0, 1).pad((1, 1, 1, 1), 0.0);
    // The images each tap reads, their size, and the output's size within them.
    let (phases, (hq, wq), (ho, wo)) = if stride == 1 {
        let (hq, wq) = (h + 2, w + 2);
        (vec![padded.reshape([cin, b * hq * wq])], (hq, wq), (h, w))
    } else {
        assert!(
            h % 2 == 0 && w % 2 == 0,
            "tap_conv: stride 2 needs even rows and columns"
        );
        let (hq, wq) = (h / 2 + 1, w / 2 + 1);
        let split = padded.reshape([cin, b, hq, 2, wq, 2]);
        let phase = |row: usize, col: usize| {
            split
                .clone()
                .narrow(3, row, 1)
                .narrow(5, col, 1)
                .reshape([cin, b * hq * wq])
        };
        (
            vec![phase(0, 0), phase(0, 1), phase(1, 0), phase(1, 1)],
            (hq, wq),
            (h / 2, w / 2),
        )
    };
    let pixels = b * hq * wq;
    // Tap (ky, kx) reads its phase shifted by (ky, kx) / stride rows and columns.
    let tap = |ky: usize, kx: usize| {
        let phase = if stride == 1 { 0 } else { (ky % 2) * 2 + kx % 2 };
        (phase, (ky / stride) * wq + kx / stride)
    };
    let reach = tap(2, 2).1;
    let span = pixels - reach;
    let mut sum: Option<Tensor<2>> = None;
    for ky in 0..3 {
        for kx in 0..3 {
            let (phase, offset) = tap(ky, kx);
            let w_tap = weight.clone().narrow(2, ky, 1).narrow(3, kx, 1).reshape([cout, cin]);
            let product = w_tap.matmul(phases[phase].clone().narrow(1, offset, span));
            sum = Some(match sum {
                Some(s) => s + product,
                None => product,
            });
        }
    }
    let sum = sum.expect("nine taps");
    // The last `reach` pixels only ever hold border outputs: pad them back to cut by rows.
    let tail = Tensor::zeros([cout, reach], &sum.device());
    Tensor::cat(vec![sum, tail], 1)
        .reshape([cout, b, hq, wq])
        .narrow(2, 0, ho)
        .narrow(3, 0, wo)
        .swap_dims(0, 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::{Device, Distribution};

    fn max_abs(a: Tensor<4>, b: Tensor<4>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    /// The values and all three gradients of `conv` on a random image equal burn's.
    fn agrees_with_burn(cin: usize, cout: usize, k: usize, stride: usize, rows: usize, cols: usize) {
        let device = Device::flex().autodiff();
        let config = Conv2dConfig::new([cin, cout], [k, k]).with_stride([stride, stride]);
        let conv = if k == 3 {
            config.with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        } else {
            config
        }
        .init(&device);
        let x: Tensor<4> = Tensor::random([2, cin, rows, cols], Distribution::Normal(0.0, 1.0), &device).require_grad();
        let reference = conv.forward(x.clone());
        let ours = forward(&conv, x.clone());
        assert_eq!(ours.dims(), reference.dims(), "k {k} stride {stride}");
        assert!(
            max_abs(ours.clone(), reference.clone()) < 1e-5,
            "values, k {k} stride {stride}"
        );
        // A loss whose gradient differs at every output.
        let upstream: Tensor<4> = Tensor::random(reference.dims(), Distribution::Normal(0.0, 1.0), &device);
        let g_ref = (reference * upstream.clone()).sum().backward();
        let g_ours = (ours * upstream).sum().backward();
        let grad_x = |g| x.grad(g).expect("x is tracked");
        assert!(
            max_abs(grad_x(&g_ref), grad_x(&g_ours)) < 1e-4,
            "x gradient, k {k} stride {stride}"
        );
        let weight = conv.weight.val();
        let dw = (weight.grad(&g_ref).unwrap() - weight.grad(&g_ours).unwrap())
            .abs()
            .max();
        assert!(dw.into_scalar::<f32>() < 1e-3, "weight gradient, k {k} stride {stride}");
        let bias = conv.bias.as_ref().unwrap().val();
        let db = (bias.grad(&g_ref).unwrap() - bias.grad(&g_ours).unwrap()).abs().max();
        assert!(db.into_scalar::<f32>() < 1e-3, "bias gradient, k {k} stride {stride}");
    }

    #[test]
    fn agrees_with_burns_conv2d_three_by_three_stride_one() {
        // Not square, and more than one image: a shift must not leak across a row or an image.
        agrees_with_burn(3, 5, 3, 1, 6, 10);
    }

    #[test]
    fn agrees_with_burns_conv2d_three_by_three_stride_two() {
        agrees_with_burn(4, 6, 3, 2, 8, 12);
    }

    #[test]
    fn agrees_with_burns_conv2d_one_by_one() {
        agrees_with_burn(5, 3, 1, 1, 4, 6);
    }
}
