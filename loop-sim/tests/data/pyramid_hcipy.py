"""Independent reference values for a modulated pyramid WFS, made with hcipy 0.7.1.

Run:  python3 pyramid_hcipy.py  > pyramid_hcipy.json   (deterministic, no randomness)

Conventions
-----------
* Pupil grid: make_pupil_grid(120, D), cell-centred; x, y in metres, origin at the pupil centre.
  Aperture: binary make_circular_aperture(D) evaluated at pixel centres (no supersampling).
* Tilt of delta lambda/D along +x:  phase = 2 pi delta x / D  (rad), i.e. E = A exp(+i phase).
  Along +y: phase = 2 pi delta y / D.
* hcipy 0.7.1 no longer accepts PyramidWavefrontSensorOptics(pupil_grid, wavelength_0=...,
  pupil_separation=1.5, num_pupil_pixels=120, q=4).  That old (<=0.3) call meant: pupil centres
  1.5 D apart (at +-0.75 D on each axis), output grid (1.5+1) D wide with ceil(120*2.5) = 300
  pixels.  The 0.7.1 equivalent used here is
      output_grid = make_pupil_grid(300, 2.5 D)          (pitch D/120, same as input)
      PyramidWavefrontSensorOptics(pupil_grid, output_grid, separation=1.5 D,
                                   pupil_diameter=D, wavelength_0=wavelength, q=4)
  (num_airy default = 60 -> focal grid 480 x 480 px spanning 120 lambda/D; refractive index 1.5).
  In 0.7.1 the pyramid facets shift each pupil image by separation/2, so the image centres are at
  (+-0.75 D, +-0.75 D) = (+-7.5 m, +-7.5 m) in output-grid coordinates.
* Modulation: ModulatedPyramidWavefrontSensorOptics(pyramid, modulation=5 lambda/D, num_steps=12)
  (slow/default method: tip-tilt mirror, 12 points at angles 0, 30, ..., 330 deg, radius 5 lambda/D).
  The detector image is the SUM of wf.power over the 12 output wavefronts.
* "Flux" = sum of that summed power over pixels.  Quadrants: output grid split at x = 0 and y = 0
  (no pixel lies on either line, because the 300-px grid is cell-centred).  Total flux = sum over
  the whole 300 x 300 output grid.
  sx = (F[x>0] - F[x<0]) / F_total,  sy = (F[y>0] - F[y<0]) / F_total.
"""
import json
import numpy as np
import hcipy
from hcipy import (make_pupil_grid, make_circular_aperture, Wavefront, make_zernike_basis,
                   PyramidWavefrontSensorOptics, ModulatedPyramidWavefrontSensorOptics)

D = 10.0
N_PUP = 120
WAVELENGTH = 1.55e-6
PUPIL_SEPARATION = 1.5          # centre-to-centre distance of pupil images, in units of D
N_OUT = int(np.ceil(N_PUP * (PUPIL_SEPARATION + 1)))   # 300
OUT_EXTENT = (PUPIL_SEPARATION + 1) * D                 # 25 m
Q = 4
MOD_LD = 5.0
NUM_STEPS = 12

pupil_grid = make_pupil_grid(N_PUP, D)
output_grid = make_pupil_grid(N_OUT, OUT_EXTENT)
aperture = make_circular_aperture(D)(pupil_grid)

pyramid = PyramidWavefrontSensorOptics(pupil_grid, output_grid, separation=PUPIL_SEPARATION * D,
                                       pupil_diameter=D, wavelength_0=WAVELENGTH, q=Q)
mpwfs = ModulatedPyramidWavefrontSensorOptics(pyramid, modulation=MOD_LD * WAVELENGTH / D,
                                              num_steps=NUM_STEPS)

xo, yo = output_grid.x, output_grid.y
centre = 0.5 * PUPIL_SEPARATION * D   # 7.5 m
CENTRES = [(sx_ * centre, sy_ * centre) for sx_ in (1, -1) for sy_ in (1, -1)]
footprint = np.zeros(output_grid.size, dtype=bool)
for c in CENTRES:
    footprint |= make_circular_aperture(D, center=c)(output_grid) > 0.5


def image(phase):
    wf = Wavefront(aperture * np.exp(1j * phase), WAVELENGTH)
    return np.asarray(sum(w.power for w in mpwfs.forward(wf)))


def signals(img):
    tot = img.sum()
    q = {'+x+y': img[(xo > 0) & (yo > 0)].sum() / tot, '-x+y': img[(xo < 0) & (yo > 0)].sum() / tot,
         '-x-y': img[(xo < 0) & (yo < 0)].sum() / tot, '+x-y': img[(xo > 0) & (yo < 0)].sum() / tot}
    sx = q['+x+y'] + q['+x-y'] - q['-x+y'] - q['-x-y']
    sy = q['+x+y'] + q['-x+y'] - q['+x-y'] - q['-x-y']
    return float(sx), float(sy), {k: float(v) for k, v in q.items()}, float(img[footprint].sum() / tot)


x, y = pupil_grid.x, pupil_grid.y
deltas = [0, 0.5, 1, 2, 3, 4, 5, 6, 8, 10]
res_x = [signals(image(2 * np.pi * d * x / D)) for d in deltas]
deltas_y = [1, 2, 4]
res_y = [signals(image(2 * np.pi * d * y / D)) for d in deltas_y]

z4 = np.asarray(make_zernike_basis(1, D, pupil_grid, starting_mode=4)[0])  # Noll 4, unit RMS
focus_a = [0.0, 0.2]
res_f = [signals(image(a * z4)) for a in focus_a]

big = res_x[-1][2]
brightest = max(big, key=big.get)
out = {
    'system': {
        'hcipy_version': hcipy.__version__, 'telescope_diameter_m': D, 'pupil_pixels': N_PUP,
        'pupil_grid': 'make_pupil_grid(120, 10.0), cell-centred, pitch D/120',
        'aperture': 'binary make_circular_aperture(D) at pixel centres, unobstructed',
        'aperture_pixels': float(aperture.sum()), 'wavelength_m': WAVELENGTH,
        'pupil_separation_D': PUPIL_SEPARATION, 'separation_m': PUPIL_SEPARATION * D,
        'output_grid_pixels': N_OUT, 'output_grid_extent_m': OUT_EXTENT, 'q': Q,
        'num_airy': float(pyramid.num_airy), 'focal_grid_pixels': int(np.sqrt(pyramid.focal_grid.size)),
        'refractive_index': 1.5, 'modulation_lambda_over_d': MOD_LD,
        'modulation_rad': MOD_LD * WAVELENGTH / D, 'num_steps': NUM_STEPS,
        'modulation_method': 'slow (tip-tilt mirror), points at angles 2*pi*k/12, k=0..11',
        'pupil_image_centres_m': [[float(a), float(b)] for a, b in CENTRES],
        'pupil_footprint_diameter_m': D,
        'tilt_convention': 'phase = 2*pi*delta*x/D (x in metres), field = A*exp(+1j*phase)',
        'quadrant_split': 'output grid split at x=0 and y=0; no pixel on either line',
        'flux': 'sum over pixels of sum over the 12 modulation steps of Wavefront.power',
    },
    'tilt_lambda_over_d': [float(d) for d in deltas],
    'tilt_lambda_over_d_description': 'tilt delta along +x in lambda/D; phase = 2*pi*delta*x/D',
    'sx': [r[0] for r in res_x],
    'sx_description': 'tilt along +x: (F[x>0]-F[x<0])/F_total over the output image',
    'sy': [r[1] for r in res_x],
    'sy_description': 'tilt along +x: (F[y>0]-F[y<0])/F_total (should be ~0)',
    'quadrant_fraction_zero_tilt': res_x[0][2],
    'quadrant_fraction_zero_tilt_description': 'flux fraction per output quadrant (keys: sign of x, sign of y) at delta=0',
    'quadrant_fraction_tilt_10': big,
    'quadrant_fraction_tilt_10_description': 'flux fraction per output quadrant at delta=10 lambda/D along +x',
    'large_tilt_direction': ('+x tilt sends light to the images at output x %s 0 (brightest quadrant at delta=10: %s)'
                             % ('>' if res_x[-1][0] > 0 else '<', brightest)),
    'tilt_y_lambda_over_d': [float(d) for d in deltas_y],
    'tilt_y_lambda_over_d_description': 'tilt delta along +y in lambda/D; phase = 2*pi*delta*y/D',
    'tilt_y_sy': [r[1] for r in res_y],
    'tilt_y_sy_description': 'tilt along +y: (F[y>0]-F[y<0])/F_total',
    'tilt_y_sx': [r[0] for r in res_y],
    'tilt_y_sx_description': 'tilt along +y: (F[x>0]-F[x<0])/F_total (should be ~0)',
    'focus_a_rad': focus_a,
    'focus_a_rad_description': 'coefficient a (rad RMS) of phase a*Z4, Z4 = hcipy Noll-4 unit-RMS Zernike on D',
    'focus_signal': [r[3] for r in res_f],
    'focus_signal_description': 'fraction of total output flux inside the four disks of diameter D centred on pupil_image_centres_m',
    'focus_sx': [r[0] for r in res_f], 'focus_sx_description': 'sx for the focus cases (should be ~0)',
    'focus_sy': [r[1] for r in res_f], 'focus_sy_description': 'sy for the focus cases (should be ~0)',
}
print(json.dumps(out, indent=1))
