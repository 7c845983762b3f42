//! Basic layers in candle-nn style (`new(.., vb)` + `Module::forward`), written with
//! primitives or with this crate's custom ops so that every parameter receives its gradient
//! (several fused candle-nn layers silently drop gradients; see ARCHITECTURE.md).

use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::ops;

/// An element-wise activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// Exact (erf) GELU, PyTorch's `nn.GELU()` default.
    Gelu,
    /// No activation.
    Identity,
}

impl Activation {
    /// Applies the activation.
    pub fn apply(self, x: &Tensor) -> Result<Tensor> {
        match self {
            Activation::Gelu => ops::gelu(x),
            Activation::Identity => Ok(x.clone()),
        }
    }
}

fn uniform(bound: f64) -> Init {
    Init::Uniform { lo: -bound, up: bound }
}

/// A fully connected layer `y = x W^T + b` over the last dimension of any-rank input.
///
/// Unlike `candle_nn::Linear`, leading dimensions are flattened into one matrix product
/// (faster on CPU than a batched product). Weights are initialised like PyTorch's
/// `nn.Linear`: uniform in `+-1/sqrt(in)`.
#[derive(Debug, Clone)]
pub struct Dense {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl Dense {
    /// A layer `in_dim -> out_dim` with bias; weights `weight [out, in]`, `bias [out]`.
    pub fn new(in_dim: usize, out_dim: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let bound = 1.0 / (in_dim as f64).sqrt();
        Self::with_init(in_dim, out_dim, uniform(bound), uniform(bound), vb)
    }

    /// A layer with explicit initialisers for weight and bias.
    pub fn with_init(
        in_dim: usize,
        out_dim: usize,
        weight_init: Init,
        bias_init: Init,
        vb: VarBuilder<'_>,
    ) -> Result<Self> {
        let weight = vb.get_with_hints((out_dim, in_dim), "weight", weight_init)?;
        let bias = vb.get_with_hints(out_dim, "bias", bias_init)?;
        Ok(Dense { weight, bias: Some(bias) })
    }

    /// A layer `in_dim -> out_dim` without bias (weight `weight [out, in]`): for an output
    /// whose constant offset nothing determines, such as an energy under a softmax.
    pub fn without_bias(in_dim: usize, out_dim: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let bound = 1.0 / (in_dim as f64).sqrt();
        let weight = vb.get_with_hints((out_dim, in_dim), "weight", uniform(bound))?;
        Ok(Dense { weight, bias: None })
    }

    /// The weight matrix `[out, in]`.
    pub fn weight(&self) -> &Tensor {
        &self.weight
    }
}

impl Dense {
    /// `activation(x W^T + b)`, with the bias and a GELU applied in one pass.
    pub fn forward_activated(&self, x: &Tensor, activation: Activation) -> Result<Tensor> {
        let dims = x.dims();
        let in_dim = dims[dims.len() - 1];
        let rows = x.elem_count() / in_dim.max(1);
        let out_dim = self.weight.dim(0)?;
        let y = x.reshape((rows, in_dim))?.matmul(&self.weight.t()?)?;
        let y = match (&self.bias, activation) {
            (Some(b), Activation::Gelu) => ops::bias_gelu(&y, b)?,
            (Some(b), Activation::Identity) => ops::add_bias(&y, b)?,
            (None, a) => a.apply(&y)?,
        };
        let mut out_dims = dims.to_vec();
        *out_dims.last_mut().expect("rank >= 1") = out_dim;
        y.reshape(out_dims)
    }
}

impl Module for Dense {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_activated(x, Activation::Identity)
    }
}

/// Layer normalisation over the last dimension (`weight`, `bias`; eps 1e-5 like PyTorch).
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl LayerNorm {
    /// A layer norm over `dim` features.
    pub fn new(dim: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let weight = vb.get_with_hints(dim, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(dim, "bias", Init::Const(0.0))?;
        Ok(LayerNorm { weight, bias, eps: 1e-5 })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        ops::layer_norm(x, &self.weight, &self.bias, self.eps)
    }
}

/// `GroupNorm(1, C)` on a channels-last map `[B, H, W, C]`: each sample is normalised over
/// all of H, W and C, then scaled and shifted per channel (the authors' "layer" norm).
#[derive(Debug, Clone)]
pub struct GroupNorm1 {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl GroupNorm1 {
    /// A norm over maps with `channels` channels.
    pub fn new(channels: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let weight = vb.get_with_hints(channels, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(channels, "bias", Init::Const(0.0))?;
        Ok(GroupNorm1 { weight, bias, eps: 1e-5 })
    }
}

impl Module for GroupNorm1 {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        ops::group_norm1(x, &self.weight, &self.bias, self.eps)
    }
}

/// A multi-layer perceptron: `Dense` layers with an activation between them (none after
/// the last). Layer `i` is named `<i>` inside the builder's scope.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
    activation: Activation,
    activate_last: bool,
}

impl Mlp {
    /// An MLP through the given widths, e.g. `[10, 128, 256, 128]`.
    pub fn new(widths: &[usize], activation: Activation, vb: VarBuilder<'_>) -> Result<Self> {
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(i, w)| Dense::new(w[0], w[1], vb.pp(i.to_string())))
            .collect::<Result<Vec<_>>>()?;
        Ok(Mlp { layers, activation, activate_last: false })
    }

    /// An MLP that also applies the activation after its last layer.
    pub fn new_activated(
        widths: &[usize],
        activation: Activation,
        vb: VarBuilder<'_>,
    ) -> Result<Self> {
        let mut mlp = Self::new(widths, activation, vb)?;
        mlp.activate_last = true;
        Ok(mlp)
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let n = self.layers.len();
        for (i, layer) in self.layers.iter().enumerate() {
            let activation = if i + 1 < n || self.activate_last {
                self.activation
            } else {
                Activation::Identity
            };
            h = layer.forward_activated(&h, activation)?;
        }
        Ok(h)
    }
}

/// PReLU with one learned slope (PyTorch's `nn.PReLU()`, initial slope 0.25).
#[derive(Debug, Clone)]
pub struct PRelu {
    slope: Tensor,
}

impl PRelu {
    /// A PReLU; its parameter is named `weight`.
    pub fn new(vb: VarBuilder<'_>) -> Result<Self> {
        let slope = vb.get_with_hints(1, "weight", Init::Const(0.25))?;
        Ok(PRelu { slope })
    }
}

impl Module for PRelu {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let pos = x.relu()?;
        let neg = (x - &pos)?;
        pos + neg.broadcast_mul(&self.slope)?
    }
}

/// A 3x3 convolution, stride 1, zero padding 1, on channels-last maps `[B, H, W, C]`.
///
/// Implemented as im2col (nine shifted views concatenated on the channel axis) and one
/// matrix product, so its backward pass is made of well-tested primitives. Weight
/// `weight [3, 3, in, out]` (HWIO), `bias [out]`.
#[derive(Debug, Clone)]
pub struct Conv3x3 {
    weight: Tensor,
    bias: Tensor,
}

impl Conv3x3 {
    /// A convolution `in_ch -> out_ch`, initialised like PyTorch's `nn.Conv2d`.
    pub fn new(in_ch: usize, out_ch: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let bound = 1.0 / ((in_ch * 9) as f64).sqrt();
        let weight = vb.get_with_hints((3, 3, in_ch, out_ch), "weight", uniform(bound))?;
        let bias = vb.get_with_hints(out_ch, "bias", uniform(bound))?;
        Ok(Conv3x3 { weight, bias })
    }
}

impl Conv3x3 {
    /// `activation(conv(x) + b)`, with the bias and a GELU applied in one pass.
    pub fn forward_activated(&self, x: &Tensor, activation: Activation) -> Result<Tensor> {
        let (b, h, w, c) = x.dims4()?;
        let out_ch = self.bias.dim(0)?;
        let cols = ops::im2col3x3(x)?;
        let w2 = self.weight.reshape((9 * c, out_ch))?;
        let y = ops::matmul(&cols.reshape((b * h * w, 9 * c))?, &w2)?;
        let y = match activation {
            Activation::Gelu => ops::bias_gelu(&y, &self.bias)?,
            Activation::Identity => ops::add_bias(&y, &self.bias)?,
        };
        y.reshape((b, h, w, out_ch))
    }
}

impl Module for Conv3x3 {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_activated(x, Activation::Identity)
    }
}

/// A convolution whose kernel equals its stride (`k x k`, stride k, no padding): each
/// non-overlapping `k x k` patch is mapped by one matrix product. Channels-last.
/// Weight `weight [k, k, in, out]`, `bias [out]`.
#[derive(Debug, Clone)]
pub struct Patchify {
    weight: Tensor,
    bias: Tensor,
    k: usize,
}

impl Patchify {
    /// A `k x k`, stride-k convolution `in_ch -> out_ch`.
    pub fn new(in_ch: usize, out_ch: usize, k: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let bound = 1.0 / ((in_ch * k * k) as f64).sqrt();
        let weight = vb.get_with_hints((k, k, in_ch, out_ch), "weight", uniform(bound))?;
        let bias = vb.get_with_hints(out_ch, "bias", uniform(bound))?;
        Ok(Patchify { weight, bias, k })
    }
}

impl Module for Patchify {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, h, w, c) = x.dims4()?;
        let k = self.k;
        let (ho, wo) = (h / k, w / k);
        let out_ch = self.bias.dim(0)?;
        let patches = x
            .reshape((b, ho, k, wo, k, c))?
            .permute((0, 1, 3, 2, 4, 5))?
            .reshape((b * ho * wo, k * k * c))?;
        patches
            .matmul(&self.weight.reshape((k * k * c, out_ch))?)
            .and_then(|y| ops::add_bias(&y, &self.bias))?
            .reshape((b, ho, wo, out_ch))
    }
}

/// A transposed convolution whose kernel equals its stride (PyTorch
/// `ConvTranspose2d(kernel_size=k, stride=k)`): every input pixel becomes a `k x k` patch.
/// Channels-last. Weight `weight [in, k, k, out]`, `bias [out]`.
#[derive(Debug, Clone)]
pub struct Unpatchify {
    weight: Tensor,
    bias: Tensor,
    k: usize,
}

impl Unpatchify {
    /// A `k x k`, stride-k transposed convolution `in_ch -> out_ch`, initialised like
    /// PyTorch's (fan-in computed from `out * k * k`).
    pub fn new(in_ch: usize, out_ch: usize, k: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let bound = 1.0 / ((out_ch * k * k) as f64).sqrt();
        let weight = vb.get_with_hints((in_ch, k, k, out_ch), "weight", uniform(bound))?;
        let bias = vb.get_with_hints(out_ch, "bias", uniform(bound))?;
        Ok(Unpatchify { weight, bias, k })
    }
}

impl Unpatchify {
    /// The output map sampled bilinearly at `uv [B, S, 2]` (as [`crate::sample_bilinear`]
    /// of [`Module::forward`]), computed only at the sample taps when the fused kernel is
    /// on: `[B, S, out]`.
    pub fn forward_sampled(&self, x: &Tensor, uv: &Tensor) -> crate::Result<Tensor> {
        ops::unpatchify_sample(x, &self.weight, &self.bias, self.k, uv)
    }
}

impl Module for Unpatchify {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        ops::primitive::unpatchify(x, &self.weight, &self.bias, self.k)
    }
}
