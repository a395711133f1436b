//! Training of the neural-network reconstructor as the paper trains it (section 3.2): simulated
//! frames of the paper's draw (48,000 to train, 12,000 to test), a dense ReLU network
//! N -> 2000 -> 100 -> M, Adam on the mean squared coefficient error. Automatic differentiation
//! and Adam come from burn (ndarray backend); weights start from our own seeded generator
//! (PyTorch's default `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`) and minibatches are shuffled by it, so
//! the same seed gives the same network. The learning rate decays geometrically from `lr` to
//! `final_lr` over the epochs.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use lantern_model::port_flux::scale_to_flux;
use lantern_model::shot_noise::draw_photon_counts;
use lantern_model::{LanternModel, ModelError, PortFlux, Reconstructor, Result};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand_distr::{Distribution, Uniform};

use crate::neural_network::{DenseLayer, NeuralReconstructor, standardise};
use crate::paper_draw::paper_draw;

/// Simulated frames: coefficients `[S x M]` and the model's intensities `[S x N]`.
#[derive(Debug, Clone)]
pub struct FrameSet {
    pub n_ports: usize,
    pub n_modes: usize,
    pub coefficients: Vec<f64>,
    pub intensities: Vec<f64>,
    /// The total flux every frame was scaled to (flux-matched frames), else `None`.
    pub matched_flux: Option<f64>,
}

impl FrameSet {
    /// `samples` frames of the paper's draw (RMS up to `max_rms_rad`) through `model`, from `seed`.
    pub fn simulate(model: &LanternModel, samples: usize, max_rms_rad: f64, seed: u64) -> Result<Self> {
        Self::simulate_reading(model, samples, max_rms_rad, seed, PortFlux::Absolute, None)
    }

    /// The same frames read as `flux` says: flux-matched, each scaled to the flat model's total
    /// flux, what a flux-normalised loop feeds its network; with `photons`, each frame's ports
    /// first drawn as the loop's lantern draws them (`lantern_loop::lantern_wfs`): Poisson counts
    /// of mean `photons x I_n` (a flat frame of throughput 1 collects `photons`), read as
    /// `counts / photons`, from their own stream of `seed`.
    pub fn simulate_reading(
        model: &LanternModel,
        samples: usize,
        max_rms_rad: f64,
        seed: u64,
        flux: PortFlux,
        photons: Option<f64>,
    ) -> Result<Self> {
        let coefficients = paper_draw(samples, model.n_modes(), max_rms_rad, seed)?;
        let mut intensities = model.intensities_batch(&coefficients);
        if let Some(photons) = photons {
            lantern_model::error::require_positive("photons", photons)?;
            let mut rng = StdRng::seed_from_u64(crate::stream_seed(seed, "photon noise"));
            draw_photon_counts(&mut intensities, photons, &mut rng);
        }
        let matched_flux = flux
            .is_matched()
            .then(|| model.intensities(&vec![0.0; model.n_modes()]).iter().sum::<f64>());
        if let Some(f) = matched_flux {
            for frame in intensities.chunks_exact_mut(model.n_ports()) {
                scale_to_flux(frame, f);
            }
        }
        Ok(Self {
            n_ports: model.n_ports(),
            n_modes: model.n_modes(),
            coefficients,
            intensities,
            matched_flux,
        })
    }

    /// Frames held.
    pub fn len(&self) -> usize {
        self.coefficients.len() / self.n_modes.max(1)
    }

    /// Whether it holds no frame.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Residual wavefront RMS (rad) of `reconstructor` on these frames:
    /// `sqrt(mean over frames of |recovered - true|^2)`.
    pub fn residual_rms_rad(&self, reconstructor: &dyn Reconstructor) -> Result<f64> {
        let recovered = reconstructor.reconstruct_batch(&self.intensities)?;
        let squared: f64 = recovered
            .iter()
            .zip(&self.coefficients)
            .map(|(r, t)| (r - t) * (r - t))
            .sum();
        Ok((squared / self.len().max(1) as f64).sqrt())
    }
}

/// How the network is trained.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSettings {
    /// Hidden layer widths (the paper's: 2000, 100).
    pub hidden: Vec<usize>,
    /// Passes over the training set.
    pub epochs: usize,
    /// Frames per Adam step.
    pub batch_size: usize,
    /// Adam's learning rate at the first epoch.
    pub learning_rate: f64,
    /// Learning rate at the last epoch.
    pub final_learning_rate: f64,
    /// L2 penalty on the weights added to Adam's gradient (0: plain Adam, the paper's).
    pub weight_decay: f64,
    /// Seed of the initial weights and of the shuffling.
    pub seed: u64,
}

impl Default for TrainingSettings {
    fn default() -> Self {
        Self {
            hidden: vec![2000, 100],
            epochs: 60,
            batch_size: 128,
            learning_rate: 1e-3,
            final_learning_rate: 1e-5,
            weight_decay: 0.0,
            seed: 1,
        }
    }
}

/// One epoch of training, as reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochRecord {
    /// 1-based.
    pub epoch: usize,
    pub learning_rate: f64,
    /// Residual RMS (rad) over the epoch's minibatches, as they were fitted.
    pub train_rms_rad: f64,
    /// Residual RMS (rad) on the test frames after the epoch.
    pub test_rms_rad: f64,
}

/// The network as burn trains it.
#[derive(Module, Debug)]
struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    /// PyTorch's default initialisation from `rng`: weights and biases uniform in
    /// `±1/sqrt(fan_in)`.
    fn new(widths: &[usize], rng: &mut StdRng, device: &Device) -> Self {
        let layers = widths
            .windows(2)
            .map(|w| {
                let bound = 1.0 / (w[0] as f32).sqrt();
                let uniform = Uniform::new_inclusive(-bound, bound).expect("a valid range");
                let weight: Vec<f32> = (0..w[0] * w[1]).map(|_| uniform.sample(rng)).collect();
                let bias: Vec<f32> = (0..w[1]).map(|_| uniform.sample(rng)).collect();
                Linear {
                    weight: Param::from_data(TensorData::new(weight, [w[0], w[1]]), device),
                    bias: Some(Param::from_data(TensorData::new(bias, [w[1]]), device)),
                }
            })
            .collect();
        Self { layers }
    }

    fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        for (k, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if k < last {
                x = burn::tensor::activation::relu(x);
            }
        }
        x
    }

    /// The trained weights as an inference network.
    fn export(
        &self,
        input_mean: Vec<f32>,
        input_scale: Vec<f32>,
        matched_flux: Option<f64>,
    ) -> Result<NeuralReconstructor> {
        let values = |t: TensorData| {
            t.try_to_vec::<f32>()
                .map_err(|e| ModelError::Physics(format!("reading the trained weights failed: {e:?}")))
        };
        let layers = self
            .layers
            .iter()
            .map(|l| {
                Ok(DenseLayer {
                    weight: values(l.weight.val().into_data())?,
                    bias: values(l.bias.as_ref().expect("every layer has a bias").val().into_data())?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let network = NeuralReconstructor::new(input_mean, input_scale, layers)?;
        match matched_flux {
            Some(flux) => network.with_matched_flux(flux),
            None => Ok(network),
        }
    }
}

/// The network of layer `widths` (inputs first) as training starts from `seed`, with unit
/// standardisation: the paper's architecture before it has learnt anything (for timing).
pub fn initial_network(widths: &[usize], seed: u64) -> Result<NeuralReconstructor> {
    if widths.len() < 2 || widths.contains(&0) {
        return Err(ModelError::Physics(format!(
            "a network needs >= 2 layer widths, all >= 1: {widths:?}"
        )));
    }
    let net = Mlp::new(widths, &mut StdRng::seed_from_u64(seed), &Device::default());
    net.export(vec![0.0; widths[0]], vec![1.0; widths[0]], None)
}

/// Mean and standard deviation of each port over the frames, the network's input standardisation.
fn port_statistics(frames: &FrameSet) -> (Vec<f32>, Vec<f32>) {
    let (n, s) = (frames.n_ports, frames.len() as f64);
    let mut mean = vec![0.0f64; n];
    let mut second = vec![0.0f64; n];
    for frame in frames.intensities.chunks_exact(n) {
        for ((m, q), v) in mean.iter_mut().zip(&mut second).zip(frame) {
            *m += v / s;
            *q += v * v / s;
        }
    }
    let scale = mean
        .iter()
        .zip(&second)
        .map(|(m, q)| ((q - m * m).max(0.0).sqrt().max(1e-12)) as f32)
        .collect();
    (mean.into_iter().map(|m| m as f32).collect(), scale)
}

fn check_settings(settings: &TrainingSettings, train: &FrameSet, test: &FrameSet) -> Result<()> {
    let parameter = |name: &'static str, value: f64, expected: &str| {
        Err(ModelError::Parameter {
            name,
            value,
            expected: expected.into(),
        })
    };
    if settings.epochs == 0 {
        return parameter("epochs", 0.0, ">= 1");
    }
    if settings.batch_size == 0 {
        return parameter("batch size", 0.0, ">= 1");
    }
    if settings.hidden.contains(&0) {
        return parameter("hidden layer width", 0.0, ">= 1");
    }
    for (name, lr) in [
        ("learning rate", settings.learning_rate),
        ("final learning rate", settings.final_learning_rate),
    ] {
        if !(lr.is_finite() && lr > 0.0) {
            return parameter(name, lr, "> 0");
        }
    }
    if !(settings.weight_decay.is_finite() && settings.weight_decay >= 0.0) {
        return parameter("weight decay", settings.weight_decay, ">= 0");
    }
    if train.is_empty() || test.is_empty() {
        return Err(ModelError::Physics(
            "training needs frames to train on and frames to test on".into(),
        ));
    }
    if (train.n_ports, train.n_modes) != (test.n_ports, test.n_modes) {
        return Err(ModelError::Physics(format!(
            "training frames are {} ports x {} modes but test frames {} x {}",
            train.n_ports, train.n_modes, test.n_ports, test.n_modes
        )));
    }
    if train.matched_flux.is_some() != test.matched_flux.is_some() {
        return Err(ModelError::Physics(
            "training and test frames must be read alike: both flux-matched or both absolute".into(),
        ));
    }
    Ok(())
}

/// Trains a network on `train`, reports each epoch (with the residual RMS on `test`) to
/// `on_epoch`, and returns the network of the last epoch with the history.
pub fn train_network(
    train: &FrameSet,
    test: &FrameSet,
    settings: &TrainingSettings,
    mut on_epoch: impl FnMut(&EpochRecord),
) -> Result<(NeuralReconstructor, Vec<EpochRecord>)> {
    check_settings(settings, train, test)?;
    let (n, m) = (train.n_ports, train.n_modes);
    let device = Device::default().autodiff();
    let mut rng = StdRng::seed_from_u64(settings.seed);
    let widths: Vec<usize> = std::iter::once(n)
        .chain(settings.hidden.iter().copied())
        .chain([m])
        .collect();
    let mut net = Mlp::new(&widths, &mut rng, &device);
    let decay_config = (settings.weight_decay > 0.0).then(|| WeightDecayConfig::new(settings.weight_decay as f32));
    let mut adam = AdamConfig::new().with_weight_decay(decay_config).init();

    let (input_mean, input_scale) = port_statistics(train);
    let standardised = standardise(&train.intensities, &input_mean, &input_scale);
    let targets: Vec<f32> = train.coefficients.iter().map(|&c| c as f32).collect();

    let decay = (settings.final_learning_rate / settings.learning_rate).powf(1.0 / (settings.epochs.max(2) - 1) as f64);
    let mut order: Vec<usize> = (0..train.len()).collect();
    let mut history = Vec::with_capacity(settings.epochs);
    for epoch in 0..settings.epochs {
        let learning_rate = settings.learning_rate * decay.powi(epoch as i32);
        order.shuffle(&mut rng);
        let mut squared_error = 0.0;
        for batch in order.chunks(settings.batch_size) {
            let b = batch.len();
            let x: Vec<f32> = batch
                .iter()
                .flat_map(|&s| &standardised[s * n..(s + 1) * n])
                .copied()
                .collect();
            let y: Vec<f32> = batch
                .iter()
                .flat_map(|&s| &targets[s * m..(s + 1) * m])
                .copied()
                .collect();
            let x = Tensor::<2>::from_data(TensorData::new(x, [b, n]), &device);
            let y = Tensor::<2>::from_data(TensorData::new(y, [b, m]), &device);
            let error = net.forward(x) - y;
            let loss = (error.clone() * error).sum().div_scalar(b as f32);
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            squared_error += loss.into_scalar::<f32>() as f64 * b as f64;
            net = adam.step(learning_rate, net, grads);
        }
        let network = net.export(input_mean.clone(), input_scale.clone(), train.matched_flux)?;
        let record = EpochRecord {
            epoch: epoch + 1,
            learning_rate,
            train_rms_rad: (squared_error / train.len() as f64).sqrt(),
            test_rms_rad: test.residual_rms_rad(&network)?,
        };
        on_epoch(&record);
        history.push(record);
    }
    Ok((net.export(input_mean, input_scale, train.matched_flux)?, history))
}
