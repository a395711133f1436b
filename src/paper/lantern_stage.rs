//! Stage 1: the paper's lantern (ideal basis) on the paper's injection: its model file, the flat
//! PSF on the entrance, the port intensities, the port-mode fields, the Jacobian at flat.

use lantern_model::zernike::noll_name;
use lantern_model::{C64, Injection};
use serde_json::json;

use super::{Context, Section, figure};
use crate::cli_error::CliError;
use crate::commands::model::{build_ideal, flat_jacobian_singular_values, save_with_card};
use crate::plot::{Image, LineAxes, Series, bar_plot, image_grid, image_plot, line_plot};

pub fn run(ctx: &Context) -> Result<Section, CliError> {
    let injection = Injection::default();
    let built = build_ideal(injection, 9, ctx.seed)?;
    let (model, optics) = (&built.model, &built.optics);
    save_with_card(model, &built.card, &ctx.file("lantern_model.npz"))?;
    let (n, m) = (model.n_ports(), model.n_modes());
    let flat = vec![0.0; m];

    // Flat PSF at the entrance, 4 decades, with the multimode core's edge.
    let grid = &optics.basis.grid;
    let psf: Vec<f64> = optics.focal_field(&flat).iter().map(|z| z.norm_sqr()).collect();
    let half = 0.5 * grid.nx as f64 * grid.delta;
    let radius = built.card.ideal_lantern.map_or(0.0, |s| s.entrance_radius_um);
    image_plot(
        &ctx.file("psf_flat.png"),
        &Image {
            data: &psf,
            nx: grid.nx,
            ny: grid.ny,
            extent: (-half, half, -half, half),
            title: format!(
                "Flat PSF at the lantern entrance (f/{}, log, 4 decades)",
                injection.f_number
            ),
            log_decades: Some(4.0),
            circles: vec![(0.0, 0.0, radius)],
        },
        "um",
    )?;

    // Port intensities of the flat wavefront.
    let y = model.intensities(&flat);
    let throughput: f64 = y.iter().sum();
    let labels: Vec<String> = (0..n).map(|p| p.to_string()).collect();
    bar_plot(
        &ctx.file("ports_flat.png"),
        "Port intensities, flat wavefront",
        "fraction of the entering power",
        &labels,
        &y,
        None,
    )?;

    // The field each port responds to: b~_p = sum_k conj(A_pk) b_k, so that v_p = <b~_p, E>.
    let a = &optics.propagation;
    let port_fields: Vec<Vec<f64>> = (0..n)
        .map(|p| {
            let coeffs: Vec<C64> = (0..n).map(|k| a[p * n + k].conj()).collect();
            optics.basis.synthesize(&coeffs).iter().map(|z| z.norm_sqr()).collect()
        })
        .collect();
    let images: Vec<Image> = port_fields
        .iter()
        .enumerate()
        .map(|(p, f)| Image {
            data: f,
            nx: grid.nx,
            ny: grid.ny,
            extent: (-half, half, -half, half),
            title: format!("port {p}"),
            log_decades: None,
            circles: vec![(0.0, 0.0, radius)],
        })
        .collect();
    image_grid(
        &ctx.file("lantern_basis.png"),
        "Port modes at the entrance (|field|^2)",
        &images,
        5,
    )?;

    // The Jacobian at flat: singular values and each mode's sensitivity.
    let s = flat_jacobian_singular_values(model);
    line_plot(
        &ctx.file("jacobian_singular_values.png"),
        &LineAxes {
            title: "Jacobian at flat: singular values",
            x_label: "index",
            y_label: "d(intensity)/d(coefficient) per rad",
            log_y: true,
        },
        &[Series {
            name: "singular values".into(),
            points: s.iter().enumerate().map(|(i, &v)| (i as f64 + 1.0, v)).collect(),
        }],
    )?;
    let (_, j) = model.jacobian(&flat);
    let nolls = &built.card.noll_modes;
    let mut mode_rows = String::from("| Noll | mode | column norm of dI/dc (per rad) |\n|---|---|---|\n");
    for (k, &noll) in nolls.iter().enumerate() {
        let norm = (0..n).map(|i| j[i * m + k].powi(2)).sum::<f64>().sqrt();
        mode_rows += &format!("| {noll} | {} | {norm:.4e} |\n", noll_name(noll));
    }
    let condition = s[0] / s[s.len() - 1];
    let figures = [
        figure(
            "flat PSF",
            "psf_flat.png",
            "The unaberrated PSF at the lantern's entrance, the focal plane the paper computes with hcipy's Fraunhofer propagator.",
        ),
        figure(
            "port intensities",
            "ports_flat.png",
            &format!(
                "The ports' intensities for a flat wavefront; they add up to the flat throughput {throughput:.3} (the paper gives no port-level figure)."
            ),
        ),
        figure(
            "port modes",
            "lantern_basis.png",
            "The entrance field that couples into each port: the lantern's basis, an orthonormal mixture of the entrance's LP modes.",
        ),
        figure(
            "Jacobian singular values",
            "jacobian_singular_values.png",
            &format!(
                "Singular values of the ports' Jacobian at flat: all {m} modes are sensed, condition number {condition:.2}."
            ),
        ),
    ]
    .concat();
    let markdown = format!(
        "{}.\n\n\
         | quantity | value |\n|---|---|\n\
         | ports N | {n} |\n| sensed modes M | {m} (Noll {}..{}) |\n| pupil | {} px across D = {} m ({} inside the aperture) |\n\
         | injection | f/{} at {} um (lambda F = {:.3} um) |\n| focal window | {} x {} px at {} um |\n\
         | flat throughput (sum of port intensities) | {throughput:.4} |\n| brightest / faintest port | {:.4} / {:.4} |\n\
         | Jacobian singular values (per rad) | {:.3e} .. {:.3e} |\n| Jacobian condition number | {condition:.2} |\n\n\
         {mode_rows}\n\
         {figures}Model file: `lantern_model.npz` (design.md's format) with its card `lantern_model.json`.\n",
        built.card.describe(),
        nolls[0],
        nolls[nolls.len() - 1],
        injection.pupil_pixels,
        injection.pupil_diameter_m,
        model.active_pixels(),
        injection.f_number,
        injection.wavelength_m * 1e6,
        injection.lambda_f_number_um(),
        grid.nx,
        grid.ny,
        grid.delta,
        y.iter().copied().fold(0.0, f64::max),
        y.iter().copied().fold(f64::INFINITY, f64::min),
        s[0],
        s[s.len() - 1],
    );
    Ok(Section {
        title: "Lantern model".into(),
        markdown,
        summary: json!({
            "ports": n, "modes": m, "pupil_pixels": model.pupil_pixels(),
            "flat_throughput": throughput, "jacobian_singular_values": s, "jacobian_condition_number": condition,
        }),
    })
}
