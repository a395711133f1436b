"""The closed loop's hcipy timing anchor, remeasured on the machine at hand: hcipy 0.7.1, the
system of examples/scao-120px-300modes.toml (120-pixel pupil, 300 Zernike modes, pyramid
modulated at 5 lambda/D in 12 steps, pupils 1.5 D apart), pyramid alone, one thread, frozen-flow
turbulence at D/r0 = 8 and the paper's integrator. Prints the median per-frame stage times over
the frames and the interaction-matrix time.

Usage: python tools/hcipy_loop_anchor.py [FRAMES (40)] [fast]; `fast` selects hcipy's fast
modulation method, which docs/performance.md's anchor uses (python3 -m venv v && v/bin/pip
install hcipy==0.7.1 first)."""
import os
for v in ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"]:
    os.environ[v] = "1"
import sys, time
import numpy as np
import hcipy as hp
from hcipy_push_pull import command_matrix

D, n, wl = 10.0, 120, 1.55e-6
frames = int(sys.argv[1]) if len(sys.argv) > 1 else 40
FAST = len(sys.argv) > 2 and sys.argv[2] == "fast"
pupil_grid = hp.make_pupil_grid(n, D)
aperture = hp.evaluate_supersampled(hp.make_circular_aperture(D), pupil_grid, 4)
modes = hp.make_zernike_basis(300, D, pupil_grid, starting_mode=2)
dm = hp.DeformableMirror(modes)
# The smallest output grid that holds the four pupils (1.5 D apart), and only their pixels as
# signals: the cheapest hcipy set-up of this system.
out_grid = hp.make_pupil_grid(int(2.5 * n), 2.5 * D)
centres = [(sx * 0.75 * D, sy * 0.75 * D) for sx in (-1, 1) for sy in (-1, 1)]
valid = np.zeros(out_grid.size, dtype=bool)
for cx, cy in centres:
    valid |= np.hypot(out_grid.x - cx, out_grid.y - cy) <= D / 2
pwfs = hp.PyramidWavefrontSensorOptics(pupil_grid, out_grid, separation=1.5 * D, pupil_diameter=D, wavelength_0=wl, q=3)
mpwfs = hp.ModulatedPyramidWavefrontSensorOptics(pwfs, 5 * wl / D, num_steps=12, fast_modulation_method=FAST)
camera = hp.NoiselessDetector(out_grid)
wf = hp.Wavefront(aperture, wl)
wf.total_power = 1

def measure(w):
    for step in mpwfs(w):
        camera.integrate(step, 1 / 12)
    img = camera.read_out()
    return (img / img.sum())[valid]

ref = measure(wf)
t0 = time.perf_counter()
cm = command_matrix(dm, measure, wf, 0.01)
t_im = time.perf_counter() - t0

r0 = D / 8.0
cn2 = hp.Cn_squared_from_fried_parameter(r0 * (500e-9 / wl) ** 1.2, 500e-9)
layer = hp.InfiniteAtmosphericLayer(pupil_grid, cn2, L0=50, velocity=10, seed=1)
stages = {k: [] for k in ["turbulence", "dm", "pyramid", "reconstruction"]}
dt = 1 / 800
for f in range(frames):
    t = time.perf_counter(); layer.t += dt; w = layer(wf); stages["turbulence"].append(time.perf_counter() - t)
    t = time.perf_counter(); w = dm.forward(w); stages["dm"].append(time.perf_counter() - t)
    t = time.perf_counter(); s = measure(w) - ref; stages["pyramid"].append(time.perf_counter() - t)
    t = time.perf_counter(); dm.actuators = 0.999 * dm.actuators - 0.3 * cm.dot(s); stages["reconstruction"].append(time.perf_counter() - t)
med = {k: 1e3 * float(np.median(v)) for k, v in stages.items()}
print("signals", int(valid.sum()))
print("hcipy per frame (ms, medians over %d frames): total %.1f, %s; interaction matrix %.1f s" % (
    frames, sum(med.values()), ", ".join("%s %.2f" % kv for kv in med.items()), t_im))
