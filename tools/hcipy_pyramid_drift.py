"""The pyramid alone's drift on the paper's system, in an independent implementation: hcipy 0.7.1
with the paper's set-up (60-pixel pupil, the aperture supersampled 6 times, 400 Zernike modes
from Noll 2, a pyramid with its pupils D apart, modulated at 5 lambda/D in 12 steps, its camera
the whole output image normalised to its sum, the interaction matrix by push-pull inverted with
hcipy's inverse_tikhonov at rcond 1e-3), frozen-flow turbulence at D/r0 = 8 at 1.55 um (L0 = 50
m, 10 m/s), gain 0.3, a leak given here. The camera has PIXELS pixels across each pupil image:
30 is the paper's (its output grid make_pupil_grid(60, 2 D)), 60 the pupil's own sampling. Prints
the Strehl (the PSF's peak over the unaberrated one's, at 1.55 um) in means over frame windows.

Usage: python tools/hcipy_pyramid_drift.py PIXELS [FRAMES (2000)] [LEAK (1.0)] [SEEDS (1,2)]
(python3 -m venv v && v/bin/pip install hcipy==0.7.1 first; docs/closed-loop.md quotes it)."""
import os
for v in ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"]:
    os.environ.setdefault(v, "1")
import sys
import numpy as np
import hcipy as hp
from hcipy_push_pull import command_matrix

pixels = int(sys.argv[1])
frames = int(sys.argv[2]) if len(sys.argv) > 2 else 2000
leak = float(sys.argv[3]) if len(sys.argv) > 3 else 1.0
seeds = [int(s) for s in sys.argv[4].split(",")] if len(sys.argv) > 4 else [1, 2]
D, n, wl = 10.0, 60, 1.55e-6
k = 2 * np.pi / wl
pupil_grid = hp.make_pupil_grid(n, D)
aperture = hp.evaluate_supersampled(hp.make_circular_aperture(D), pupil_grid, 6)
dm = hp.DeformableMirror(hp.make_zernike_basis(400, D, pupil_grid, starting_mode=2))
out_grid = hp.make_pupil_grid(2 * pixels, 2 * D)
pwfs = hp.PyramidWavefrontSensorOptics(pupil_grid, out_grid, separation=D, wavelength_0=wl)
mpwfs = hp.ModulatedPyramidWavefrontSensorOptics(pwfs, 5 * wl / D, 12)
camera = hp.NoiselessDetector(out_grid)
wf = hp.Wavefront(aperture, wl)
wf.total_power = 1
focal_grid = hp.make_focal_grid(q=2, num_airy=16, spatial_resolution=wl / D)
focal = hp.FraunhoferPropagator(pupil_grid, focal_grid)
peak = focal(wf).power.max()


def measure(w):
    for step in mpwfs(w):
        camera.integrate(step, 1)
    img = camera.read_out()
    return img / img.sum()


# The DM's surface is half the phase it adds (reflection): a probe of 0.01 rad of phase.
probe = 0.01 / (2 * k)
reference = measure(wf)
command = command_matrix(dm, measure, wf, probe)

cn2 = hp.Cn_squared_from_fried_parameter(D / 8.0, wl)
windows = [(100, 200), (200, 400), (800, 1000), (1800, 2000), (2800, 3000)]
windows = [w for w in windows if w[1] <= frames]
print("camera %d px across a pupil image, leak %g, D/r0 = 8 at 1.55 um, %d frames" % (pixels, leak, frames))
for seed in seeds:
    layer = hp.InfiniteAtmosphericLayer(pupil_grid, cn2, L0=50, velocity=10, seed=seed)
    dm.flatten()
    strehl = []
    for f in range(frames):
        if f > 0:
            layer.t += 1 / 800
        w = dm.forward(layer(wf))
        strehl.append(focal(w).power.max() / peak)
        dm.actuators = leak * dm.actuators - 0.3 * command.dot(measure(w) - reference)
    print("seed %d: %s" % (seed, ", ".join("frames %d..%d %.3f" % (a, b, np.mean(strehl[a:b])) for a, b in windows)))
