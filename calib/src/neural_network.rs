//! The neural-network reconstructor of the paper (section 3.2, after Norris et al. 2020): a dense
//! network N -> 2000 -> 100 -> M with ReLU on the hidden layers and a linear output in radians,
//! trained on simulated frames (`network_training`). Each port's intensity is standardised,
//! `x = (I - mean) / scale`, with the training set's statistics, so the network sees inputs of
//! unit spread whatever the lantern's throughput. A network trained flux-matched
//! (`lantern_model::PortFlux::Matched`) scales each frame to the flat model's total flux first,
//! as its training frames were: it reads the ports' shape, the same for any total flux.
//!
//! This file holds the trained network for inference, single-precision matrix products with no
//! learning framework in the loop, and its `.npz` file: `input_mean`, `input_scale` float32 [N],
//! then `weight_0`, `bias_0`, `weight_1`, ... float32, `weight_k` of shape [inputs, outputs];
//! a flux-matched network also `input_flux` float64 [1], the total flux each frame is scaled to;
//! a network trained on noisy ports also `training_photons` float64 [1], their photons a frame.

use std::path::Path;

use faer::Par;
use lantern_model::array_io::{NpzOut, NpzReader};
use lantern_model::dense::matmul_f32;
use lantern_model::error::require_positive;
use lantern_model::port_flux::scale_to_flux;
use lantern_model::{ModelError, Reconstructor, Result};
use rayon::prelude::*;

/// `(I - mean) / scale` port by port, frames `[S x N]` with `N` = `mean.len()`.
pub fn standardise(intensities: &[f64], mean: &[f32], scale: &[f32]) -> Vec<f32> {
    let n = mean.len();
    intensities
        .iter()
        .enumerate()
        .map(|(i, &v)| (v as f32 - mean[i % n]) / scale[i % n])
        .collect()
}

/// One dense layer, `y = x W + b`.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseLayer {
    /// Row-major `[inputs x outputs]`.
    pub weight: Vec<f32>,
    /// `[outputs]`.
    pub bias: Vec<f32>,
}

impl DenseLayer {
    /// Inputs of the layer.
    pub fn inputs(&self) -> usize {
        self.weight.len() / self.bias.len().max(1)
    }

    /// Outputs of the layer.
    pub fn outputs(&self) -> usize {
        self.bias.len()
    }
}

/// A trained network: intensities `[N]` -> coefficients `[M]` (rad).
#[derive(Debug, Clone, PartialEq)]
pub struct NeuralReconstructor {
    input_mean: Vec<f32>,
    input_scale: Vec<f32>,
    layers: Vec<DenseLayer>,
    /// The total flux each frame is scaled to before standardising, when trained flux-matched.
    matched_flux: Option<f64>,
    /// Photons a frame of the Poisson noise on its training ports (`None`: noise free).
    training_photons: Option<f64>,
}

/// Frames per block of the batched forward pass: large enough for efficient matrix products,
/// small enough that the hidden activations stay in cache.
const BLOCK_FRAMES: usize = 256;

impl NeuralReconstructor {
    /// A network from its standardisation and layers; the layers must chain (each one's outputs
    /// are the next one's inputs) and every number must be finite, with positive scales.
    pub fn new(input_mean: Vec<f32>, input_scale: Vec<f32>, layers: Vec<DenseLayer>) -> Result<Self> {
        let shape_error = |array: String, found: Vec<usize>, expected: String| ModelError::Shape {
            origin: "neural network".into(),
            array,
            found,
            expected,
        };
        if layers.is_empty() {
            return Err(ModelError::Physics("a neural network needs at least one layer".into()));
        }
        if input_scale.len() != input_mean.len() {
            return Err(shape_error(
                "input_scale".into(),
                vec![input_scale.len()],
                format!("[{}] like input_mean", input_mean.len()),
            ));
        }
        let mut inputs = input_mean.len();
        for (k, layer) in layers.iter().enumerate() {
            if layer.bias.is_empty() || layer.weight.len() != inputs * layer.bias.len() {
                return Err(shape_error(
                    format!("weight_{k}"),
                    vec![layer.weight.len()],
                    format!("{inputs} x {} values (inputs x outputs)", layer.bias.len()),
                ));
            }
            inputs = layer.bias.len();
        }
        let values = input_mean
            .iter()
            .chain(&input_scale)
            .chain(layers.iter().flat_map(|l| l.weight.iter().chain(&l.bias)));
        if let Some(index) = values.into_iter().position(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite {
                origin: "neural network".into(),
                array: "weights".into(),
                index,
            });
        }
        if let Some(&bad) = input_scale.iter().find(|&&s| s <= 0.0) {
            return Err(ModelError::Parameter {
                name: "input_scale",
                value: bad as f64,
                expected: "> 0 for every port".into(),
            });
        }
        Ok(Self {
            input_mean,
            input_scale,
            layers,
            matched_flux: None,
            training_photons: None,
        })
    }

    /// The same network reading each frame scaled to the total `flux` (trained flux-matched).
    pub fn with_matched_flux(mut self, flux: f64) -> Result<Self> {
        self.matched_flux = Some(require_positive("input_flux", flux)?);
        Ok(self)
    }

    /// The same network, recorded as trained on ports with the photon noise of `photons` a frame.
    pub fn with_training_photons(mut self, photons: f64) -> Result<Self> {
        self.training_photons = Some(require_positive("training_photons", photons)?);
        Ok(self)
    }

    /// Photons a frame of the noise on its training ports (`None`: trained noise free).
    pub fn training_photons(&self) -> Option<f64> {
        self.training_photons
    }

    /// The total flux each frame is scaled to, if the network was trained flux-matched.
    pub fn matched_flux(&self) -> Option<f64> {
        self.matched_flux
    }

    /// The layers, input to output.
    pub fn layers(&self) -> &[DenseLayer] {
        &self.layers
    }

    /// Sizes of the hidden layers (the paper's: 2000, 100).
    pub fn hidden_sizes(&self) -> Vec<usize> {
        self.layers[..self.layers.len() - 1]
            .iter()
            .map(DenseLayer::outputs)
            .collect()
    }

    /// Standardised inputs `[S x N]` of frames `[S x N]`, each scaled to the matched flux first
    /// when the network was trained so.
    pub fn standardise(&self, intensities: &[f64]) -> Vec<f32> {
        match self.matched_flux {
            None => standardise(intensities, &self.input_mean, &self.input_scale),
            Some(flux) => {
                let mut scaled = intensities.to_vec();
                for frame in scaled.chunks_exact_mut(self.input_mean.len()) {
                    scale_to_flux(frame, flux);
                }
                standardise(&scaled, &self.input_mean, &self.input_scale)
            }
        }
    }

    /// Outputs `[S x M]` of standardised inputs `[S x N]` (`S` = `frames`), matrix products on
    /// `par` threads.
    fn forward_standardised(&self, x: &[f32], frames: usize, par: Par) -> Vec<f32> {
        let mut activation = x.to_vec();
        for (k, layer) in self.layers.iter().enumerate() {
            let (inputs, outputs) = (layer.inputs(), layer.outputs());
            let mut next = vec![0.0f32; frames * outputs];
            matmul_f32(&mut next, &activation, &layer.weight, (frames, inputs, outputs), par);
            let hidden = k + 1 < self.layers.len();
            for row in next.chunks_exact_mut(outputs) {
                for (v, b) in row.iter_mut().zip(&layer.bias) {
                    *v += b;
                    if hidden {
                        *v = v.max(0.0);
                    }
                }
            }
            activation = next;
        }
        activation
    }

    /// Writes the network to an `.npz` file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut out = NpzOut::create(path)?;
        let n = self.input_mean.len();
        out.add("input_mean", &[n], &self.input_mean)?;
        out.add("input_scale", &[n], &self.input_scale)?;
        if let Some(flux) = self.matched_flux {
            out.add("input_flux", &[1], &[flux])?;
        }
        if let Some(photons) = self.training_photons {
            out.add("training_photons", &[1], &[photons])?;
        }
        for (k, layer) in self.layers.iter().enumerate() {
            out.add(
                &format!("weight_{k}"),
                &[layer.inputs(), layer.outputs()],
                &layer.weight,
            )?;
            out.add(&format!("bias_{k}"), &[layer.outputs()], &layer.bias)?;
        }
        out.finish()
    }

    /// Reads a network written by [`save`](Self::save) (or by numpy with the same arrays).
    pub fn load(path: &Path) -> Result<Self> {
        let mut npz = NpzReader::open(path)?;
        let origin = path.display().to_string();
        let input_mean = npz.required::<f32>("input_mean", "float32 [N]")?;
        input_mean.require_shape(&origin, "input_mean", &[None])?;
        let input_scale = npz.required::<f32>("input_scale", "float32 [N]")?;
        input_scale.require_shape(&origin, "input_scale", &[Some(input_mean.data.len())])?;
        let mut layers = Vec::new();
        while let Some(weight) = npz.optional::<f32>(&format!("weight_{}", layers.len()))? {
            let k = layers.len();
            weight.require_shape(&origin, &format!("weight_{k}"), &[None, None])?;
            let bias = npz.required::<f32>(&format!("bias_{k}"), "float32 [outputs]")?;
            bias.require_shape(&origin, &format!("bias_{k}"), &[Some(weight.shape[1])])?;
            layers.push(DenseLayer {
                weight: weight.data,
                bias: bias.data,
            });
        }
        if layers.is_empty() {
            return Err(ModelError::MissingArray {
                path: path.to_path_buf(),
                array: "weight_0".into(),
                expected: "float32 [N, hidden]".into(),
            });
        }
        let mut network = Self::new(input_mean.data, input_scale.data, layers).map_err(|e| e.with_origin(&origin))?;
        if let Some(flux) = npz.optional::<f64>("input_flux")? {
            flux.require_shape(&origin, "input_flux", &[Some(1)])?;
            network = network
                .with_matched_flux(flux.data[0])
                .map_err(|e| e.with_origin(&origin))?;
        }
        if let Some(photons) = npz.optional::<f64>("training_photons")? {
            photons.require_shape(&origin, "training_photons", &[Some(1)])?;
            network = network
                .with_training_photons(photons.data[0])
                .map_err(|e| e.with_origin(&origin))?;
        }
        Ok(network)
    }
}

impl Reconstructor for NeuralReconstructor {
    fn name(&self) -> &str {
        "nn"
    }

    fn n_ports(&self) -> usize {
        self.input_mean.len()
    }

    fn n_modes(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs()
    }

    fn reconstruct_checked(&self, intensities: &[f64]) -> Vec<f64> {
        let x = self.standardise(intensities);
        self.forward_standardised(&x, 1, Par::Seq)
            .into_iter()
            .map(f64::from)
            .collect()
    }

    /// Frames in blocks, each block one matrix product per layer, blocks in parallel.
    fn reconstruct_batch(&self, intensities: &[f64]) -> Result<Vec<f64>> {
        let n = self.n_ports();
        self.check_batch(intensities)?;
        Ok(intensities
            .par_chunks(BLOCK_FRAMES * n)
            .flat_map_iter(|block| {
                let x = self.standardise(block);
                self.forward_standardised(&x, block.len() / n, Par::Seq)
                    .into_iter()
                    .map(f64::from)
            })
            .collect())
    }
}
