//! `lantern model build | eval | info`.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use lantern_calib::screen_comparison::{ScreenSpec, compare_on_screens};
use lantern_model::array_io::{Array, read_npy, write_npy};
use lantern_model::bpm_basis::load_basis;
use lantern_model::dense::singular_values;
use lantern_model::ideal_lantern::IdealLanternSpec;
use lantern_model::model_file::{load_model, save_model};
use lantern_model::{Injection, LanternModel, LanternOptics};

use crate::cli_error::CliError;
use crate::model_card::ModelCard;

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Build the paper's lantern on the paper's injection (f/6.5, 1.55 um, D = 10 m).
    Build {
        /// Source of the input basis: `ideal` (LP modes of the entrance mixed by a random unitary)
        /// or a basis file from `lantern bpm`.
        #[arg(long, default_value = "ideal")]
        basis: String,
        /// Pupil pixels across the diameter.
        #[arg(long, default_value_t = 60)]
        pupil_pixels: usize,
        /// Number of sensed Zernike modes, Noll 2..=(modes + 1).
        #[arg(long, default_value_t = 9)]
        modes: usize,
        /// Seed of the ideal lantern's random unitary.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output lantern-model file (.npz); a model card (.json) is written beside it.
        #[arg(long)]
        out: PathBuf,
    },
    /// Port intensities float64 [S, N] of modal coefficients float64 [S, M].
    Eval {
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        coefficients: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Print N, M, P, the flat-wavefront throughput and the Jacobian's singular values at flat.
    Info {
        /// A lantern-model file (.npz).
        model: PathBuf,
    },
    /// How far a model is from a reference model in what the ports see: the relative difference
    /// of the port intensities on random screens (the paper's draw, median and worst) and of the
    /// Jacobian at flat. Both models must sense the same modes on the same pupil.
    Compare {
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        reference: PathBuf,
        /// Random screens.
        #[arg(long, default_value_t = 500)]
        screens: usize,
        /// Their RMS is uniform in [min, max] rad.
        #[arg(long, default_value_t = 0.0)]
        min_rms_rad: f64,
        #[arg(long, default_value_t = 1.0)]
        max_rms_rad: f64,
        /// Content beyond the models' modes: an isotropic random direction over the Zernikes
        /// after them, up to --higher-order-noll, of this RMS (rad; 0: none). Both models' modes
        /// must be the Zernikes Noll 2..M+1.
        #[arg(long, default_value_t = 0.0)]
        higher_order_rms_rad: f64,
        /// The last Noll index of the higher-order content.
        #[arg(long, default_value_t = 100)]
        higher_order_noll: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Also write the figures as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// A lantern built from a basis source: the physical chain, its collapsed model, its card.
pub struct BuiltLantern {
    pub optics: LanternOptics,
    pub model: LanternModel,
    pub card: ModelCard,
}

/// Builds the paper's ideal lantern with `modes` sensed modes (Noll 2..).
pub fn build_ideal(injection: Injection, modes: usize, seed: u64) -> Result<BuiltLantern, CliError> {
    if modes == 0 {
        return Err(CliError::Usage("--modes must be at least 1".into()));
    }
    let injection = injection.validated()?;
    let spec = IdealLanternSpec::default();
    let lantern = spec.build(injection.wavelength_m * 1e6, seed)?;
    let nolls: Vec<usize> = (2..2 + modes).collect();
    let card = ModelCard::ideal(&spec, &lantern, &injection, &nolls, seed);
    let optics = LanternOptics::new(injection, &nolls, lantern.basis, lantern.propagation)?;
    let model = optics.collapse()?;
    Ok(BuiltLantern { optics, model, card })
}

/// Builds a lantern model from a basis file (`lantern bpm`), the propagation matrix the identity.
pub fn build_from_basis_file(injection: Injection, modes: usize, path: &Path) -> Result<BuiltLantern, CliError> {
    if modes == 0 {
        return Err(CliError::Usage("--modes must be at least 1".into()));
    }
    let injection = injection.validated()?;
    let basis = load_basis(path)?;
    let identity = lantern_model::propagation::identity(basis.len());
    let nolls: Vec<usize> = (2..2 + modes).collect();
    let card = ModelCard::from_file(path, &injection, &nolls);
    let optics = LanternOptics::new(injection, &nolls, basis, identity)?;
    let model = optics.collapse()?;
    Ok(BuiltLantern { optics, model, card })
}

/// Writes a model and its card.
pub fn save_with_card(model: &LanternModel, card: &ModelCard, path: &Path) -> Result<(), CliError> {
    save_model(model, path)?;
    card.save_beside(path)
}

pub fn run(command: ModelCommand) -> Result<(), CliError> {
    match command {
        ModelCommand::Build {
            basis,
            pupil_pixels,
            modes,
            seed,
            out,
        } => {
            let injection = Injection {
                pupil_pixels,
                ..Injection::default()
            };
            let built = if basis == "ideal" {
                build_ideal(injection, modes, seed)?
            } else {
                build_from_basis_file(injection, modes, Path::new(&basis))?
            };
            save_with_card(&built.model, &built.card, &out)?;
            println!(
                "wrote {} (N = {}, M = {}, P = {}, flat throughput {:.4})",
                out.display(),
                built.model.n_ports(),
                built.model.n_modes(),
                built.model.pupil_pixels(),
                built.model.flat_throughput()
            );
            Ok(())
        }
        ModelCommand::Eval {
            model,
            coefficients,
            out,
        } => {
            let lantern = load_model(&model)?;
            let (s, c) = read_coefficients(&coefficients, lantern.n_modes())?;
            let y = lantern.intensities_batch(&c);
            write_npy(&out, &[s, lantern.n_ports()], &y)?;
            println!("wrote {} ({s} x {} port intensities)", out.display(), lantern.n_ports());
            Ok(())
        }
        ModelCommand::Info { model } => {
            let lantern = load_model(&model)?;
            print!("{}", describe_model(&model, &lantern));
            Ok(())
        }
        ModelCommand::Compare {
            model,
            reference,
            screens,
            min_rms_rad,
            max_rms_rad,
            higher_order_rms_rad,
            higher_order_noll,
            seed,
            json,
        } => {
            let (a, b) = (load_model(&model)?, load_model(&reference)?);
            let spec = ScreenSpec::in_modes(screens, (min_rms_rad, max_rms_rad), seed)
                .with_higher_order(higher_order_rms_rad, higher_order_noll);
            let c = compare_on_screens(&a, &b, &spec)
                .map_err(|e| CliError::Usage(format!("{} against {}: {e}", model.display(), reference.display())))?;
            let beyond = if higher_order_rms_rad > 0.0 {
                format!(" plus {higher_order_rms_rad} rad RMS up to Noll {higher_order_noll}")
            } else {
                String::new()
            };
            println!(
                "{} against {}: port intensities differ by {:.3e} (median) and {:.3e} (worst) over {} screens of RMS uniform in [{min_rms_rad}, {max_rms_rad}] rad{beyond}; Jacobian at flat by {:.3e}; flat throughput {:.5} against {:.5}",
                model.display(),
                reference.display(),
                c.intensity_median,
                c.intensity_max,
                c.screens,
                c.jacobian_at_flat,
                c.flat_throughput[0],
                c.flat_throughput[1]
            );
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&c).expect("serialises");
                std::fs::write(&path, text).map_err(|e| CliError::io(&path, e))?;
            }
            Ok(())
        }
    }
}

/// Reads coefficients float64 [S, M] (or one vector [M]) for a model of `m` modes.
pub fn read_coefficients(path: &Path, m: usize) -> Result<(usize, Vec<f64>), CliError> {
    let origin = path.display().to_string();
    let array: Array<f64> = read_npy(path, "coefficients")?;
    if array.shape.len() == 1 {
        array.require_shape(&origin, "coefficients", &[Some(m)])?;
    } else {
        array.require_shape(&origin, "coefficients", &[None, Some(m)])?;
    }
    array.require_finite(&origin, "coefficients")?;
    let s = if array.shape.len() == 1 { 1 } else { array.shape[0] };
    Ok((s, array.data))
}

/// Singular values of the Jacobian at flat (per radian), descending.
pub fn flat_jacobian_singular_values(model: &LanternModel) -> Vec<f64> {
    let (_, j) = model.jacobian(&vec![0.0; model.n_modes()]);
    singular_values(&j, model.n_ports(), model.n_modes())
}

/// The text `lantern model info` prints.
pub fn describe_model(path: &Path, model: &LanternModel) -> String {
    let s = flat_jacobian_singular_values(model);
    let condition = s.first().copied().unwrap_or(0.0) / s.last().copied().unwrap_or(f64::NAN);
    let mut text = format!("lantern model {}\n", path.display());
    text += &format!(
        "  N = {} ports, M = {} modes, P = {} pupil pixels ({} inside the aperture)\n",
        model.n_ports(),
        model.n_modes(),
        model.pupil_pixels(),
        model.active_pixels()
    );
    if let Some(w) = model.wavelength_m() {
        text += &format!("  wavelength: {:.4} um\n", w * 1e6);
    }
    text += &format!(
        "  flat-wavefront throughput: {:.6} (sum of the port intensities)\n",
        model.flat_throughput()
    );
    let values: Vec<String> = s.iter().map(|v| format!("{v:.4e}")).collect();
    text += &format!("  Jacobian at flat, singular values (per rad): {}\n", values.join(" "));
    text += &format!("  Jacobian condition number: {condition:.3}\n");
    match ModelCard::load_beside(path) {
        Some(card) => text += &format!("  basis: {}\n", card.describe()),
        None => text += "  basis: unknown (no model card beside the file)\n",
    }
    text
}
