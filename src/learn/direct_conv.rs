//! Direct convolution for inference on the CPU: the range net's 3 × 3 and
//! 1 × 1 convolutions without an im2col buffer.
//!
//! burn Flex's conv2d copies its input to channels-last on one thread and
//! fills an im2col tile per 512 output pixels before each gemm. At the 16
//! channels of the range net's full-resolution level that bookkeeping costs
//! more than the arithmetic (`lidarflow bench segment` measures both). Here
//! the kernel accumulates [`BLOCK`] output channels × [`LANES`] pixels of an
//! output row in registers over every input channel and tap, reading the
//! input rows where they lie, then adds the bias (and a residual) and applies
//! the ReLU on the way out.
//!
//! Activations are [`Planes`], channel-major like burn's tensors, each
//! channel inside a border of zeros one pixel wide, so a tap never tests
//! bounds. A task computes one output row of every channel, so the input
//! rows it reads stay in cache for every block of output channels (a task
//! per block, streaming the whole input each, was 1.8× slower on the 128-channel
//! layer; interleaving channels within rows 1.3×).
//!
//! Inference only: nothing here records gradients. The results equal burn's
//! to float rounding (the sums run in another order); the tests check that
//! against burn's own `Conv2d`.

use burn::nn::conv::Conv2d;
use burn::nn::PaddingConfig2d;
use rayon::prelude::*;

/// Pixels of one output row accumulated at once (two 8-wide vectors).
const LANES: usize = 16;
/// Output channels accumulated at once.
const BLOCK: usize = 4;

/// Feature maps with a zero border, channel-major (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Planes {
    /// Channels.
    pub channels: usize,
    /// Image rows, without the border.
    pub rows: usize,
    /// Image columns, without the border.
    pub cols: usize,
    /// Floats per stored row: the columns rounded up to [`LANES`], plus the border.
    stride: usize,
    data: Vec<f32>,
}

impl Planes {
    /// All zeros.
    pub fn zeros(channels: usize, rows: usize, cols: usize) -> Self {
        let stride = cols.div_ceil(LANES) * LANES + 2;
        Self {
            channels,
            rows,
            cols,
            stride,
            data: vec![0.0; channels * (rows + 2) * stride],
        }
    }

    /// Floats per channel, border included.
    fn plane(&self) -> usize {
        (self.rows + 2) * self.stride
    }

    /// Index of channel `c`, row `y`, column `x` (inside the border).
    fn index(&self, c: usize, y: usize, x: usize) -> usize {
        c * self.plane() + (y + 1) * self.stride + x + 1
    }

    /// The value of channel `c` at row `y`, column `x`.
    pub fn get(&self, c: usize, y: usize, x: usize) -> f32 {
        self.data[self.index(c, y, x)]
    }

    /// Fill every pixel from `f(channel, row, column)`, channels in parallel.
    fn from_fn(channels: usize, rows: usize, cols: usize, f: impl Fn(usize, usize, usize) -> f32 + Sync) -> Self {
        let mut out = Self::zeros(channels, rows, cols);
        let (plane, stride) = (out.plane(), out.stride);
        out.data.par_chunks_mut(plane).enumerate().for_each(|(c, dst)| {
            for y in 0..rows {
                for (x, v) in dst[(y + 1) * stride + 1..][..cols].iter_mut().enumerate() {
                    *v = f(c, y, x);
                }
            }
        });
        out
    }

    /// From channel-major data `[channels, rows, cols]`.
    pub fn from_channel_major(data: &[f32], channels: usize, rows: usize, cols: usize) -> Self {
        assert_eq!(
            data.len(),
            channels * rows * cols,
            "channel-major data of the wrong length"
        );
        Self::from_fn(channels, rows, cols, |c, y, x| data[(c * rows + y) * cols + x])
    }

    /// Channel-major data `[channels, rows, cols]`, without the border.
    pub fn to_channel_major(&self) -> Vec<f32> {
        let plane = self.rows * self.cols;
        let mut out = vec![0.0; self.channels * plane];
        out.par_chunks_mut(plane.max(1)).enumerate().for_each(|(c, dst)| {
            for y in 0..self.rows {
                let from = self.index(c, y, 0);
                dst[y * self.cols..][..self.cols].copy_from_slice(&self.data[from..from + self.cols]);
            }
        });
        out
    }

    /// Nearest-neighbour ×2 upsampling.
    pub fn upsampled(&self) -> Self {
        Self::from_fn(self.channels, 2 * self.rows, 2 * self.cols, |c, y, x| {
            self.get(c, y / 2, x / 2)
        })
    }

    /// Each stored row split into its even and odd columns, `half` floats
    /// each, so a stride-2 tap reads contiguous floats: `[channels, rows + 2, 2 · half]`.
    fn deinterleaved(&self, half: usize) -> Vec<f32> {
        let mut out = vec![0.0; self.channels * (self.rows + 2) * 2 * half];
        out.par_chunks_mut(2 * half).enumerate().for_each(|(r, dst)| {
            let src = &self.data[r * self.stride..][..self.stride];
            let (even, odd) = dst.split_at_mut(half);
            for (j, pair) in src.chunks(2).enumerate() {
                even[j] = pair[0];
                if let Some(&v) = pair.get(1) {
                    odd[j] = v;
                }
            }
        });
        out
    }
}

/// One convolution's weights, packed for the kernel: per block of [`BLOCK`]
/// output channels, per input channel and tap, the block's weights side by
/// side (zero past the last output channel).
#[derive(Debug, Clone, PartialEq)]
pub struct DirectConv {
    inputs: usize,
    outputs: usize,
    /// 1 or 3.
    kernel: usize,
    /// 1 or 2.
    stride: usize,
    weights: Vec<f32>,
    bias: Vec<f32>,
}

impl DirectConv {
    /// Pack `weight` (`[outputs, inputs, kernel, kernel]`, burn's layout) and
    /// `bias`. A 3 × 3 convolution pads by one pixel, a 1 × 1 by none, as the
    /// range net's do.
    ///
    /// # Panics
    /// On a kernel other than 1 or 3, a stride other than 1 or 2, or data of the wrong length.
    pub fn new(weight: &[f32], bias: Option<&[f32]>, [outputs, inputs, kernel]: [usize; 3], stride: usize) -> Self {
        assert!(
            kernel == 1 || kernel == 3,
            "direct convolution: {kernel} × {kernel} kernels are not supported"
        );
        assert!(
            stride == 1 || stride == 2,
            "direct convolution: stride {stride} is not supported"
        );
        let taps = kernel * kernel;
        assert_eq!(weight.len(), outputs * inputs * taps, "weights of the wrong length");
        let blocks = outputs.div_ceil(BLOCK);
        let mut weights = vec![0.0; blocks * inputs * taps * BLOCK];
        for o in 0..outputs {
            for i in 0..inputs {
                for t in 0..taps {
                    weights[(((o / BLOCK) * inputs + i) * taps + t) * BLOCK + o % BLOCK] =
                        weight[(o * inputs + i) * taps + t];
                }
            }
        }
        let mut padded_bias = vec![0.0; blocks * BLOCK];
        if let Some(b) = bias {
            assert_eq!(b.len(), outputs, "bias of the wrong length");
            padded_bias[..outputs].copy_from_slice(b);
        }
        Self {
            inputs,
            outputs,
            kernel,
            stride,
            weights,
            bias: padded_bias,
        }
    }

    /// Pack a burn `Conv2d`.
    ///
    /// # Panics
    /// On a convolution the kernel does not cover: groups, dilation, a
    /// non-square kernel or stride, or padding other than 1 (3 × 3) or none (1 × 1).
    pub fn from_burn(conv: &Conv2d) -> Self {
        let [outputs, inputs, kh, kw] = conv.weight.val().dims();
        let padding = match conv.padding {
            PaddingConfig2d::Valid => 0,
            PaddingConfig2d::Explicit(top, left, bottom, right) if top == left && left == bottom && bottom == right => {
                top
            }
            ref other => panic!("direct convolution: padding {other:?} is not supported"),
        };
        assert!(
            kh == kw
                && conv.stride[0] == conv.stride[1]
                && conv.groups == 1
                && conv.dilation == [1, 1]
                && padding == kh / 2,
            "direct convolution: only square kernels padded to keep the size, without groups or dilation"
        );
        let weight: Vec<f32> = floats(conv.weight.val().into_data());
        let bias = conv.bias.as_ref().map(|b| floats(b.val().into_data()));
        Self::new(&weight, bias.as_deref(), [outputs, inputs, kh], conv.stride[0])
    }

    /// Convolve the channels of `inputs`, taken in order as one stack (a
    /// concatenation without the copy), add the bias and `residual` (shaped
    /// as the output), then apply the ReLU if `relu`.
    ///
    /// # Panics
    /// If the inputs' channels do not add up to the weights', their sizes
    /// differ, or `residual` is not shaped as the output.
    pub fn forward(&self, inputs: &[&Planes], residual: Option<&Planes>, relu: bool) -> Planes {
        self.forward_with(inputs, residual, relu, fma_available())
    }

    /// [`DirectConv::forward`] on the AVX2 + FMA kernel if `fma` (which the
    /// caller has checked the CPU has), else on the portable one.
    fn forward_with(&self, inputs: &[&Planes], residual: Option<&Planes>, relu: bool, fma: bool) -> Planes {
        let channels: usize = inputs.iter().map(|p| p.channels).sum();
        assert_eq!(channels, self.inputs, "direct convolution: input channels");
        let (rows, cols) = (inputs[0].rows, inputs[0].cols);
        assert!(
            inputs.iter().all(|p| (p.rows, p.cols) == (rows, cols)),
            "direct convolution: inputs of different sizes"
        );
        let (out_rows, out_cols) = match self.stride {
            1 => (rows, cols),
            _ => (rows.div_ceil(2), cols.div_ceil(2)),
        };
        let mut out = Planes::zeros(self.outputs, out_rows, out_cols);
        if let Some(r) = residual {
            assert_eq!(
                (r.channels, r.rows, r.cols),
                (self.outputs, out_rows, out_cols),
                "residual shape"
            );
        }
        // Stride 2 reads even and odd columns apart; the halves are long enough
        // for the last block of output pixels.
        let half = (inputs[0].stride / 2).max(out.stride - 1);
        let deinterleaved: Vec<Vec<f32>> = if self.stride == 2 {
            inputs.iter().map(|p| p.deinterleaved(half)).collect()
        } else {
            Vec::new()
        };
        let sources: Vec<Source> = inputs
            .iter()
            .enumerate()
            .map(|(i, p)| match self.stride {
                1 => Source::stride_one(p, self.kernel),
                _ => Source::stride_two(&deinterleaved[i], p, half),
            })
            .collect();
        let task = RowTask {
            conv: self,
            sources: &sources,
            residual: residual.map(|r| r.data.as_slice()),
            relu,
            plane: out.plane(),
            stride: out.stride,
            cols: out_cols,
            out: OutputRows(out.data.as_mut_ptr()),
        };
        // One task per output row: the input rows it reads stay in cache
        // while it computes every block of channels.
        (0..out_rows).into_par_iter().for_each(|y| {
            #[cfg(target_arch = "x86_64")]
            if fma {
                // SAFETY: the CPU has AVX2 and FMA (the caller's check), and each task writes its own row.
                unsafe { task.run_fma(y) };
                return;
            }
            let _ = fma;
            // SAFETY: each task writes its own row.
            unsafe { task.run::<{ cfg!(target_arch = "aarch64") }>(y) };
        });
        out
    }
}

/// The output's floats, written by many tasks, each into its own row of every channel.
struct OutputRows(*mut f32);

// SAFETY: tasks write disjoint rows (see `RowTask::run`), and the buffer outlives them.
unsafe impl Send for OutputRows {}
unsafe impl Sync for OutputRows {}

/// The floats of a tensor's data.
fn floats(data: burn::tensor::TensorData) -> Vec<f32> {
    data.try_into_vec::<f32>().expect("f32 tensor data")
}

/// Whether the CPU fuses multiply and add in 8-wide vectors.
fn fma_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Where one input's taps lie: for output row `y` and column `x`, tap
/// (ky, kx) of channel `c` is `data[y * row_step + c * channel_step + rows[ky] + cols[kx] + x]`.
struct Source<'a> {
    data: &'a [f32],
    channels: usize,
    row_step: usize,
    channel_step: usize,
    rows: [usize; 3],
    cols: [usize; 3],
}

impl<'a> Source<'a> {
    fn stride_one(p: &'a Planes, kernel: usize) -> Self {
        let row = p.stride;
        let rows = if kernel == 1 {
            [row + 1, 0, 0]
        } else {
            [0, row, 2 * row]
        };
        Self {
            data: &p.data,
            channels: p.channels,
            row_step: row,
            channel_step: p.plane(),
            rows,
            cols: [0, 1, 2],
        }
    }

    /// Over [`Planes::deinterleaved`] data of `p`: tap (ky, kx) of output
    /// column x reads padded column 2x + kx, which is even column x (kx = 0),
    /// odd column x (kx = 1) or even column x + 1 (kx = 2).
    fn stride_two(data: &'a [f32], p: &Planes, half: usize) -> Self {
        let row = 2 * half;
        Self {
            data,
            channels: p.channels,
            row_step: 2 * row,
            channel_step: (p.rows + 2) * row,
            rows: [0, row, 2 * row],
            cols: [0, half, 1],
        }
    }
}

/// One convolution over its inputs, run one output row at a time.
struct RowTask<'a> {
    conv: &'a DirectConv,
    sources: &'a [Source<'a>],
    /// The residual's floats, laid out as the output's.
    residual: Option<&'a [f32]>,
    relu: bool,
    plane: usize,
    stride: usize,
    cols: usize,
    out: OutputRows,
}

impl RowTask<'_> {
    /// [`RowTask::run`] with AVX2 and FMA.
    ///
    /// # Safety
    /// As `run`, on a CPU with both.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_fma(&self, y: usize) {
        self.run::<true>(y)
    }

    /// Write output row `y` of every channel; `FUSED` multiplies and adds in one rounding.
    ///
    /// # Safety
    /// No other task writes row `y` meanwhile, and the output outlives the call.
    #[inline(always)]
    unsafe fn run<const FUSED: bool>(&self, y: usize) {
        match (self.conv.kernel, self.conv.stride) {
            (1, _) => self.run_kernel::<1, 1, FUSED>(y),
            (_, 1) => self.run_kernel::<3, 1, FUSED>(y),
            _ => self.run_kernel::<3, 2, FUSED>(y),
        }
    }

    #[inline(always)]
    unsafe fn run_kernel<const K: usize, const STRIDE: usize, const FUSED: bool>(&self, y: usize) {
        let conv = self.conv;
        let per_block = conv.inputs * K * K * BLOCK;
        for block in 0..conv.outputs.div_ceil(BLOCK) {
            let weights = &conv.weights[block * per_block..][..per_block];
            let mut x0 = 0;
            while x0 < self.cols {
                let mut acc = [[0f32; LANES]; BLOCK];
                let mut first = 0; // the stack's channel of this source's first
                for s in self.sources {
                    let (data, rows, cols) = (s.data, s.rows, s.cols);
                    let (channel_step, row_at) = (s.channel_step, y * s.row_step + x0);
                    for c in 0..s.channels {
                        for ky in 0..K {
                            // The index spelled out per row from locals, not carried in
                            // running offsets nor read from `s` here: 1.7× faster
                            // on the 128-channel layer.
                            let base = c * channel_step + row_at + rows[ky];
                            let wt = &weights[((first + c) * K + ky) * K * BLOCK..][..K * BLOCK];
                            // Stride 1 reads columns 0, 1, 2 of one run of constant
                            // length, so no tap needs a bounds check of its own.
                            let run = &data[base..base + LANES + 2];
                            for kx in 0..K {
                                // By value: a copy keeps the block in registers.
                                let v: [f32; LANES] = if STRIDE == 1 {
                                    run[kx..kx + LANES].try_into().expect("LANES")
                                } else {
                                    data[base + cols[kx]..][..LANES].try_into().expect("LANES")
                                };
                                let wk: [f32; BLOCK] = wt[kx * BLOCK..(kx + 1) * BLOCK].try_into().expect("BLOCK");
                                for j in 0..BLOCK {
                                    for l in 0..LANES {
                                        acc[j][l] = if FUSED {
                                            wk[j].mul_add(v[l], acc[j][l])
                                        } else {
                                            acc[j][l] + wk[j] * v[l]
                                        };
                                    }
                                }
                            }
                        }
                    }
                    first += s.channels;
                }
                let n = LANES.min(self.cols - x0);
                for (j, sums) in acc.iter().enumerate().take(BLOCK.min(conv.outputs - block * BLOCK)) {
                    let o = block * BLOCK + j;
                    let at = o * self.plane + (y + 1) * self.stride + 1 + x0;
                    for (l, &sum) in sums.iter().enumerate().take(n) {
                        let mut v = sum + conv.bias[o];
                        if let Some(r) = self.residual {
                            v += r[at + l];
                        }
                        // SAFETY: inside the output (channel o, row y, a column below
                        // `cols`), in the row only this task writes (the caller's promise).
                        unsafe { *self.out.0.add(at + l) = if self.relu { v.max(0.0) } else { v } };
                    }
                }
                x0 += LANES;
            }
        }
    }
}

/// Each pixel's normal along its ray (horizontal, from the sensor) and across
/// it, from the input image's position and normal channels `x` and `n` (the
/// first of two each); the direct twin of the range net's `ray_frame_normal`.
pub fn ray_frame_normal(input: &Planes, x: usize, n: usize) -> Planes {
    Planes::from_fn(2, input.rows, input.cols, |c, row, col| {
        let (px, py) = (input.get(x, row, col), input.get(x + 1, row, col));
        let reach = (px * px + py * py).sqrt().max(1e-6);
        let (cos, sin) = (px / reach, py / reach);
        let (nx, ny) = (input.get(n, row, col), input.get(n + 1, row, col));
        if c == 0 {
            nx * cos + ny * sin
        } else {
            ny * cos - nx * sin
        }
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution, Tensor, TensorData};

    fn burn_conv(inputs: usize, outputs: usize, kernel: usize, stride: usize) -> Conv2d {
        crate::learn::range_net::conv2d(inputs, outputs, kernel, stride, &Device::flex())
    }

    fn random(shape: [usize; 4]) -> Tensor<4> {
        Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &Device::flex())
    }

    fn planes(t: &Tensor<4>) -> Planes {
        let [_, c, h, w] = t.dims();
        Planes::from_channel_major(&floats(t.clone().into_data()), c, h, w)
    }

    /// Within 1e-4 of burn's `reference`, element by element.
    pub(crate) fn assert_close(direct: &[f32], reference: &[f32]) {
        assert_eq!(direct.len(), reference.len());
        let worst = direct
            .iter()
            .zip(reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(worst < 1e-4, "largest difference from burn: {worst}");
    }

    /// Each kernel and stride on the AVX2 kernel if `fma`, else the portable
    /// one, against burn's `Conv2d` on a `[1, inputs, rows, cols]` input.
    fn each_kernel_equals_burns(inputs: usize, outputs: usize, [rows, cols]: [usize; 2], fma: bool) {
        for (kernel, stride) in [(3, 1), (3, 2), (1, 1)] {
            let conv = burn_conv(inputs, outputs, kernel, stride);
            let x = random([1, inputs, rows, cols]);
            let reference = conv.forward(x.clone());
            let direct = DirectConv::from_burn(&conv).forward_with(&[&planes(&x)], None, false, fma);
            let [_, _, h, w] = reference.dims();
            assert_eq!((direct.rows, direct.cols), (h, w), "kernel {kernel}, stride {stride}");
            assert_close(&direct.to_channel_major(), &floats(reference.into_data()));
        }
    }

    #[test]
    fn every_kernel_and_stride_equals_burns_conv2d_on_sizes_that_are_no_multiple_of_the_block() {
        // 7 × 21: the rows odd for the stride, the columns past one block of 16 pixels;
        // 6 outputs leave the second block of 4 channels half empty.
        each_kernel_equals_burns(5, 6, [7, 21], fma_available());
    }

    #[test]
    fn the_portable_kernel_equals_burns_too() {
        // The AVX2 kernel is the one this machine picks; the other CPUs' path runs here on demand.
        each_kernel_equals_burns(6, 5, [5, 19], false);
    }

    #[test]
    fn two_inputs_convolve_as_their_concatenation_with_residual_and_relu() {
        let conv = burn_conv(7, 5, 3, 1);
        let (a, b, r) = (random([1, 3, 6, 18]), random([1, 4, 6, 18]), random([1, 5, 6, 18]));
        let reference =
            burn::tensor::activation::relu(conv.forward(Tensor::cat(vec![a.clone(), b.clone()], 1)) + r.clone());
        let direct = DirectConv::from_burn(&conv).forward(&[&planes(&a), &planes(&b)], Some(&planes(&r)), true);
        assert_close(&direct.to_channel_major(), &floats(reference.into_data()));
    }

    #[test]
    fn planes_keep_a_zero_border_and_upsample_by_nearest_pixel() {
        let data: Vec<f32> = (1..=6).map(|v| v as f32).collect();
        let p = Planes::from_channel_major(&data, 1, 2, 3);
        assert_eq!(p.to_channel_major(), data);
        assert!(p.data[..p.stride].iter().all(|&v| v == 0.0), "top border");
        assert_eq!(p.data[p.index(0, 0, 0) - 1], 0.0, "left border");
        let up = p.upsampled().to_channel_major();
        let expected = TensorData::new(data, [1, 1, 2, 3]);
        let t = Tensor::<4>::from_data(expected, &Device::flex());
        let reference = floats(
            t.reshape([1, 1, 2, 1, 3, 1])
                .expand([1, 1, 2, 2, 3, 2])
                .reshape([1, 1, 4, 6])
                .into_data(),
        );
        assert_eq!(up, reference);
    }
}
