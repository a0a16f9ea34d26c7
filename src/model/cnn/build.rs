//! A network's layers (`cnn::layers`) as engine ops over named
//! channels-last values: the one builder the detector and the pose
//! estimator share; each builds its own inputs and outputs around it.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use super::layers::{ActivationName, BatchNormSpec, Layer};
use crate::error::{Error, Result};
use crate::graph::Graph;
use crate::io::tensor::{shape_str, Tensor};
use crate::ops::{
    Add, Concat, Conv2d, ConvActivation, CopyPart, MaxPool2d, Resize2d, ResizeMode, ValueId,
};

/// Each convolution's constants as folded (batch norm, input scale), by
/// layer output: a network planned for several batch sizes (the pose
/// estimator's sessions) shares one copy, and the CPU plans then share
/// their packing of it too (`cpu::pack_weights`).
pub type Folded = std::sync::Mutex<BTreeMap<String, FoldedConv>>;

/// One convolution's folded weight and bias.
pub type FoldedConv = (Arc<Vec<f32>>, Option<Arc<Vec<f32>>>);

/// A network's layers as engine ops, over named channels-last values; the
/// detector and the pose estimator build their own inputs and outputs around it.
pub(crate) struct Build<'a> {
    /// Constants folded by earlier builds of the same network.
    folded: Option<&'a Folded>,
    /// The value the first layers read.
    input_name: &'a str,
    /// Folded into the convolutions that read the input (1 when there is none).
    scale: f32,
    tensors: &'a BTreeMap<String, Tensor>,
    used: BTreeSet<&'a str>,
    pub(crate) graph: Graph,
    batch: usize,
    values: BTreeMap<String, Image>,
}

/// A channels-last image value: its id and `[height, width, channels]`.
#[derive(Clone, Copy)]
pub(crate) struct Image {
    pub(crate) id: ValueId,
    pub(crate) hwc: [usize; 3],
}

impl<'a> Build<'a> {
    /// An empty graph for `batch` images whose layers read `input_name`,
    /// `scale` folded into the convolutions that read it.
    pub(crate) fn new(
        input_name: &'a str,
        scale: f32,
        tensors: &'a BTreeMap<String, Tensor>,
        batch: usize,
    ) -> Self {
        Build {
            folded: None,
            input_name,
            scale,
            tensors,
            used: BTreeSet::new(),
            graph: Graph::default(),
            batch,
            values: BTreeMap::new(),
        }
    }

    /// Reuses (and adds to) the constants of `folded`.
    pub(crate) fn with_folded(mut self, folded: &'a Folded) -> Self {
        self.folded = Some(folded);
        self
    }

    /// Names `id` (`[batch, h, w, c]`) as the value the first layers read.
    pub(crate) fn set_input(&mut self, id: ValueId, hwc: [usize; 3]) {
        self.values
            .insert(self.input_name.to_string(), Image { id, hwc });
    }

    /// Every layer, in order; each value is then known by its name.
    pub(crate) fn layers(&mut self, layers: &'a [Layer]) -> Result<()> {
        for (k, layer) in layers.iter().enumerate() {
            self.check_reads_of_input(k, layer)?;
            let out = self
                .layer(layer)
                .map_err(|e| in_layer(k, layer.output(), e))?;
            self.values.insert(layer.output().to_string(), out);
        }
        Ok(())
    }

    /// Images per run.
    pub(crate) fn batch(&self) -> usize {
        self.batch
    }

    /// The image a layer wrote.
    pub(crate) fn written(&self, name: &str) -> Image {
        self.values[name]
    }

    /// Every tensor of the file was read: a file whose config forgot one is refused.
    pub(crate) fn check_all_used(&self) -> Result<()> {
        let unused: Vec<&String> = self
            .tensors
            .keys()
            .filter(|n| !self.used.contains(n.as_str()))
            .collect();
        match unused.first() {
            None => Ok(()),
            Some(n) => Err(Error::tensor(
                n.as_str(),
                format!(
                    "is in the file but no layer reads it ({} unused tensors): the file and its config disagree",
                    unused.len()
                ),
            )),
        }
    }

    /// Marks a tensor read by something other than a layer.
    pub(crate) fn tensor_for(&mut self, name: &'a str, shape: &[usize]) -> Result<&'a Tensor> {
        self.tensor(name, shape)
    }

    /// The input's scale is folded into the convolutions that read it, so
    /// only convolutions may read a scaled input.
    fn check_reads_of_input(&self, k: usize, layer: &Layer) -> Result<()> {
        let name = self.input_name;
        let reads_image = match layer {
            Layer::Conv2d { .. } => false,
            Layer::MaxPool2d { input, .. } | Layer::ResizeBilinear { input, .. } => input == name,
            Layer::Concat { inputs, .. } | Layer::Add { inputs, .. } => {
                inputs.iter().any(|i| i == name)
            }
        };
        if reads_image && self.scale != 1.0 {
            return Err(Error::Plan(format!(
                "layers[{k}] (`{}`) reads the input `{name}`: its scale is folded into \
                 convolutions, so only convolutions may read it",
                layer.output(),
            )));
        }
        Ok(())
    }
}

fn in_layer(k: usize, output: &str, e: Error) -> Error {
    match e {
        Error::Plan(m) => Error::Plan(format!("layers[{k}] (`{output}`): {m}")),
        other => other,
    }
}

impl<'a> Build<'a> {
    fn value(&self, name: &str) -> Image {
        // The config check guarantees every read value was written before.
        self.values[name]
    }

    fn tensor(&mut self, name: &'a str, shape: &[usize]) -> Result<&'a Tensor> {
        let Some(t) = self.tensors.get(name) else {
            return Err(Error::tensor(
                name,
                format!("missing (expected shape {})", shape_str(shape)),
            ));
        };
        if t.shape != shape {
            return Err(Error::tensor(
                name,
                format!(
                    "has shape {}, but its layer needs {}",
                    shape_str(&t.shape),
                    shape_str(shape)
                ),
            ));
        }
        if let Some(i) = t.data.iter().position(|v| !v.is_finite()) {
            return Err(Error::tensor(name, format!("element {i} is {}", t.data[i])));
        }
        self.used.insert(name);
        Ok(t)
    }

    /// The weight and bias with batch norm folded in: per output channel,
    /// `f = scale / √(variance + epsilon)`, `w' = f · w`, `b' = f · (b − mean) + offset`.
    fn fold_batch_norm(
        &mut self,
        bn: &'a BatchNormSpec,
        w: &[f32],
        bias: Option<Vec<f32>>,
        cout: usize,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let mean = self.tensor(&bn.mean, &[cout])?.data.clone();
        let var = self.tensor(&bn.variance, &[cout])?;
        if let Some(i) = var.data.iter().position(|&v| v + bn.epsilon <= 0.0) {
            return Err(Error::tensor(
                bn.variance.as_str(),
                format!(
                    "element {i} is {}: variance + epsilon must be positive",
                    var.data[i]
                ),
            ));
        }
        let var = var.data.clone();
        let scale = match &bn.scale {
            Some(n) => self.tensor(n, &[cout])?.data.clone(),
            None => vec![1.0; cout],
        };
        let offset = match &bn.offset {
            Some(n) => self.tensor(n, &[cout])?.data.clone(),
            None => vec![0.0; cout],
        };
        let per = w.len() / cout.max(1);
        let mut w = w.to_vec();
        let mut b = bias.unwrap_or_else(|| vec![0.0; cout]);
        for co in 0..cout {
            // In f64: the folded values are rounded once.
            let f = scale[co] as f64 / (var[co] as f64 + bn.epsilon as f64).sqrt();
            for v in &mut w[co * per..(co + 1) * per] {
                *v = (*v as f64 * f) as f32;
            }
            b[co] = ((b[co] as f64 - mean[co] as f64) * f + offset[co] as f64) as f32;
        }
        Ok((w, b))
    }

    fn temp(&mut self, name: &str, hwc: [usize; 3]) -> ValueId {
        self.graph
            .temp(name, vec![self.batch, hwc[0], hwc[1], hwc[2]])
    }

    fn layer(&mut self, layer: &'a Layer) -> Result<Image> {
        match layer {
            Layer::Conv2d {
                input,
                output,
                weight,
                bias,
                stride,
                pad,
                groups,
                activation,
                slope,
                batch_norm,
                ..
            } => self.conv(&ConvLayer {
                input,
                output,
                weight,
                bias: bias.as_deref(),
                stride: *stride,
                pad: *pad,
                groups: *groups,
                act: match activation {
                    ActivationName::None => ConvActivation::None,
                    ActivationName::Relu => ConvActivation::Relu,
                    ActivationName::Relu6 => ConvActivation::Relu6,
                    ActivationName::LeakyRelu => ConvActivation::LeakyRelu(slope.unwrap_or(0.01)),
                    ActivationName::Silu => ConvActivation::Silu,
                },
                batch_norm: batch_norm.as_ref(),
            }),
            Layer::MaxPool2d {
                input,
                output,
                kernel,
                stride,
                pad,
            } => self.max_pool(input, output, *kernel, *stride, *pad),
            Layer::Concat { inputs, output } => self.concat(inputs, output),
            Layer::ResizeBilinear {
                input,
                output,
                size,
            } => self.resize(input, output, *size),
            Layer::Add { inputs, output } => self.add(inputs, output),
        }
    }

    fn conv(&mut self, c: &ConvLayer<'a>) -> Result<Image> {
        let x = self.value(c.input);
        let [h, w, cin] = x.hwc;
        let [cout, kh, kw] = self.conv_shape(c, cin)?;
        let (w_id, bias_id) = self.conv_constants(c, [cout, kh, kw, cin / c.groups])?;
        let mut op = Conv2d {
            x: x.id,
            w: w_id,
            bias: bias_id,
            y: 0,
            batch: self.batch,
            height: h,
            width: w,
            cin,
            cout,
            kernel: [kh, kw],
            stride: c.stride,
            pad: c.pad,
            groups: c.groups,
            act: c.act,
        };
        crate::ops::OpInfo::check(&op).map_err(Error::Plan)?;
        let [oh, ow] = op.out_size();
        op.y = self.temp(c.output, [oh, ow, cout]);
        let id = self.graph.push(op)?;
        Ok(Image {
            id,
            hwc: [oh, ow, cout],
        })
    }

    /// `[cout, kh, kw]` of a convolution's weight, checked against its groups.
    fn conv_shape(&self, c: &ConvLayer<'a>, cin: usize) -> Result<[usize; 3]> {
        let t = self
            .tensors
            .get(c.weight)
            .ok_or_else(|| Error::tensor(c.weight, "missing (a [cout, kh, kw, cin] weight)"))?;
        let [cout, kh, kw] = match t.shape[..] {
            [co, a, b, _] => [co, a, b],
            _ => {
                return Err(Error::tensor(
                    c.weight,
                    format!(
                        "has shape {}; [cout, kh, kw, cin] is expected",
                        shape_str(&t.shape)
                    ),
                ))
            }
        };
        if !cin.is_multiple_of(c.groups) || !cout.is_multiple_of(c.groups) {
            return Err(Error::Plan(format!(
                "{cin} input and {cout} output channels do not split into {} groups",
                c.groups
            )));
        }
        Ok([cout, kh, kw])
    }

    /// The weight (the input scale folded in where it reads the image) and
    /// the bias (batch norm folded in where there is one) as constants.
    fn conv_constants(
        &mut self,
        c: &ConvLayer<'a>,
        shape: [usize; 4],
    ) -> Result<(ValueId, Option<ValueId>)> {
        let cout = shape[0];
        let wt = self.tensor(c.weight, &shape)?;
        let earlier = self
            .folded
            .and_then(|f| f.lock().ok()?.get(c.output).cloned());
        let (data, bias) = match earlier {
            Some(d) => {
                self.mark_folded(c);
                d
            }
            None => {
                let d = self.fold(c, wt.data.clone(), cout)?;
                if let Some(f) = self.folded.and_then(|f| f.lock().ok()) {
                    let mut f = f;
                    f.insert(c.output.to_string(), d.clone());
                }
                d
            }
        };
        let w_id = self.graph.constant(c.weight, shape.to_vec(), data);
        let bias_id = bias.map(|b| {
            let name = c
                .bias
                .map_or_else(|| format!("{}.folded_bias", c.output), str::to_string);
            self.graph.constant(name, vec![cout], b)
        });
        Ok((w_id, bias_id))
    }

    /// The tensors a convolution's folding reads, as read (its constants
    /// came from an earlier build).
    fn mark_folded(&mut self, c: &ConvLayer<'a>) {
        self.used.extend(c.bias);
        if let Some(bn) = c.batch_norm {
            self.used.extend([bn.mean.as_str(), bn.variance.as_str()]);
            self.used.extend(bn.scale.as_deref());
            self.used.extend(bn.offset.as_deref());
        }
    }

    /// A convolution's weight `wt` and bias, the input scale and batch norm folded in.
    fn fold(&mut self, c: &ConvLayer<'a>, wt: Vec<f32>, cout: usize) -> Result<FoldedConv> {
        // conv(s·x) = conv_{s·w}(x): the 1/255 scale costs nothing, padding stays zero.
        let scale = self.scale;
        let mut data: Vec<f32> = if c.input == self.input_name && scale != 1.0 {
            wt.iter().map(|v| v * scale).collect()
        } else {
            wt
        };
        let mut bias = match c.bias {
            Some(bn) => Some(self.tensor(bn, &[cout])?.data.clone()),
            None => None,
        };
        if let Some(bn) = c.batch_norm {
            let (w, b) = self.fold_batch_norm(bn, &data, bias.take(), cout)?;
            data = w;
            bias = Some(b);
        }
        Ok((Arc::new(data), bias.map(Arc::new)))
    }

    fn max_pool(
        &mut self,
        input: &str,
        output: &str,
        kernel: [usize; 2],
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> Result<Image> {
        let x = self.value(input);
        let [h, w, c] = x.hwc;
        let mut op = MaxPool2d {
            x: x.id,
            y: 0,
            batch: self.batch,
            height: h,
            width: w,
            channels: c,
            kernel,
            stride,
            pad,
        };
        crate::ops::OpInfo::check(&op).map_err(Error::Plan)?;
        let [oh, ow] = op.out_size();
        op.y = self.temp(output, [oh, ow, c]);
        let id = self.graph.push(op)?;
        Ok(Image {
            id,
            hwc: [oh, ow, c],
        })
    }

    /// Channels of images of one size, side by side.
    fn concat(&mut self, inputs: &[String], output: &str) -> Result<Image> {
        let parts: Vec<Image> = inputs.iter().map(|n| self.value(n)).collect();
        let [h, w, _] = parts[0].hwc;
        if let Some(p) = parts.iter().find(|p| p.hwc[..2] != [h, w]) {
            return Err(Error::Plan(format!(
                "concat of a {h}x{w} and a {}x{} image",
                p.hwc[0], p.hwc[1]
            )));
        }
        let total: usize = parts.iter().map(|p| p.hwc[2]).sum();
        let mut copies = Vec::new();
        let mut at = 0;
        for p in &parts {
            copies.push(CopyPart {
                src: p.id,
                src_stride: p.hwc[2],
                src_offset: 0,
                len: p.hwc[2],
                dst_offset: at,
            });
            at += p.hwc[2];
        }
        let y = self.temp(output, [h, w, total]);
        let id = self.graph.push(Concat {
            parts: copies,
            y,
            groups: self.batch * h * w,
            out_width: total,
        })?;
        Ok(Image {
            id,
            hwc: [h, w, total],
        })
    }

    fn resize(&mut self, input: &str, output: &str, size: [usize; 2]) -> Result<Image> {
        let x = self.value(input);
        let [h, w, c] = x.hwc;
        let y = self.temp(output, [size[0], size[1], c]);
        let id = self.graph.push(Resize2d {
            x: x.id,
            y,
            batch: self.batch,
            height: h,
            width: w,
            channels: c,
            out: size,
            mode: ResizeMode::Bilinear,
        })?;
        Ok(Image {
            id,
            hwc: [size[0], size[1], c],
        })
    }

    fn add(&mut self, inputs: &[String], output: &str) -> Result<Image> {
        let (a, b) = (self.value(&inputs[0]), self.value(&inputs[1]));
        if a.hwc != b.hwc {
            return Err(Error::Plan(format!(
                "add of {} and {}",
                shape_str(&a.hwc),
                shape_str(&b.hwc)
            )));
        }
        let y = self.temp(output, a.hwc);
        let id = self.graph.push(Add {
            a: a.id,
            b: b.id,
            y,
            len: self.batch * a.hwc.iter().product::<usize>(),
        })?;
        Ok(Image { id, hwc: a.hwc })
    }
}

/// A convolution layer's fields, as the config gives them.
struct ConvLayer<'a> {
    input: &'a str,
    output: &'a str,
    weight: &'a str,
    bias: Option<&'a str>,
    stride: [usize; 2],
    pad: [usize; 4],
    groups: usize,
    act: ConvActivation,
    batch_norm: Option<&'a BatchNormSpec>,
}
