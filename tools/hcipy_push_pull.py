"""The command matrix of an hcipy DM for a sensor, shared by the tools' hcipy scripts: every
actuator pushed and pulled by `probe` about a flat DM, the interaction matrix of the sensor's
signals `measure(wavefront)`, inverted with hcipy's inverse_tikhonov at rcond 1e-3."""
import numpy as np
import hcipy as hp


def command_matrix(dm, measure, wf, probe):
    columns = []
    for j in range(dm.num_actuators):
        dm.flatten()
        dm.actuators[j] = probe
        plus = measure(dm.forward(wf))
        dm.actuators[j] = -probe
        minus = measure(dm.forward(wf))
        columns.append((plus - minus) / (2 * probe))
    dm.flatten()
    return hp.inverse_tikhonov(np.array(columns).T, rcond=1e-3)
