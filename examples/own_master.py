"""Your own master over the FMUs, on fmpy: model I (bounce) in about forty lines.

The two beam FMUs step side by side on a fixed step. After each step the master looks at
the gap g = z_piezo - z_driving + gap_m (docs/design.md, "Conventions"); when it has
closed, the step is rolled back (fmi2GetFMUstate / fmi2SetFMUstate) and the impact time is
bisected to 1e-12 s. There the project's public contact helper,
``piezofmu.cosim.contact.restitution_impulse``, gives Newton's restitution impulse between
the two effective tip masses, and the master hands it to the FMUs through their ``impulse``
inputs (applied at the start of the next doStep).

Kept short on purpose: no sticking or chatter (``piezofmu.simulate`` handles both, and
much more), and a touch-and-return inside one step is missed, so the step is short.

    python examples/own_master.py [CONFIG] [--stop S] [--out DIR]
"""
import argparse
from pathlib import Path

import piezofmu
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.simulation import apply_start_values
from piezofmu.cosim.contact import gap, restitution_impulse
from piezofmu.run.wiring import fmu_parameters

EXAMPLES = Path(__file__).resolve().parent
STEP, TOLERANCE = 1e-4, 1e-12        # s: communication step, impact time tolerance


class Beam:
    """One beam FMU on fmpy: instantiated, parameters set, initialized at t = 0."""

    def __init__(self, path, name, parameters):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate()
        apply_start_values(self.fmu, self.md, parameters)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, name, value):
        self.fmu.setReal([self.vr[name]], [value])


def run(config, fmu_dir, stop, step=STEP):
    """Co-simulate ``config`` (dict) to ``stop`` (s) on communication steps of ``step`` (s);
    the impacts as (t, ImpactOutcome) and the harvested energy (J)."""
    p = fmu_parameters(config)
    driving = Beam(fmu_dir / "DrivingBeam.fmu", "driving", p["driving"])
    piezo = Beam(fmu_dir / "PiezoBimorph.fmu", "piezo", p["piezo"])
    e, rest_gap = config["contact"]["restitution"], config["contact"]["gap_m"]

    def advance(t, h):
        for beam in (driving, piezo):
            beam.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def gap_now():
        return gap(driving.get("z")[0], piezo.get("z")[0], rest_gap)

    t, impacts = 0.0, []
    while t < stop - 1e-12:
        h = min(step, stop - t)
        saved = [beam.fmu.getFMUstate() for beam in (driving, piezo)]
        advance(t, h)
        if gap_now() < 0.0:                      # closed in (t, t + h]: bisect the time
            lo, hi = 0.0, h
            while hi - lo > TOLERANCE:
                mid = 0.5 * (lo + hi)
                for beam, state in zip((driving, piezo), saved):
                    beam.fmu.setFMUstate(state)
                advance(t, mid)
                lo, hi = (mid, hi) if gap_now() > 0.0 else (lo, mid)
            for beam, state in zip((driving, piezo), saved):
                beam.fmu.setFMUstate(state)
            advance(t, lo)                          # just before the contact, g > 0
            (vd, md), (vp, mp) = driving.get("zdot", "m_eff"), piezo.get("zdot", "m_eff")
            outcome = restitution_impulse(vd, vp, md, mp, e)
            driving.set("impulse", -outcome.impulse)    # J on the upper tip, -J on the lower
            piezo.set("impulse", outcome.impulse)
            impacts.append((t + lo, outcome))
            h = lo
        for beam, state in zip((driving, piezo), saved):
            beam.fmu.freeFMUstate(state)
        t += h
    energy = piezo.get("energy")[0]
    for beam in (driving, piezo):
        beam.fmu.terminate()
        beam.fmu.freeInstance()
    return impacts, energy


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("config", nargs="?", default=EXAMPLES / "model1_bounce.toml")
    p.add_argument("--step", type=float, default=STEP,
                   help=f"communication step, s (default {STEP:g}; short: no dips missed)")
    p.add_argument("--stop", type=float, default=0.3, help="simulated time, s")
    p.add_argument("--out", type=Path, default=Path("out/own_master"))
    args = p.parse_args(argv)
    if not args.step > 0:
        raise SystemExit(f"own_master.py: error: --step must be > 0, got {args.step!r}")
    config = piezofmu.load_config(args.config, {"simulation.stop_time_s": args.stop})
    if config["contact"]["mode"] != "bounce":
        raise SystemExit("own_master.py: error: contact.mode must be 'bounce' (this master "
                         "has no controller gate and no pluck)")
    fmu_dir = piezofmu.build_fmus(args.out / "fmus")[0].parent
    impacts, energy = run(config, fmu_dir, args.stop, args.step)
    print(f"{'t (s)':>16}{'approach (m/s)':>16}{'impulse (N s)':>15}")
    for t, o in impacts:
        print(f"{t:16.12f}{o.vd_before - o.vp_before:16.6g}{o.impulse:15.6g}")
    print(f"{len(impacts)} impacts in {args.stop:g} s; harvested {energy:.6e} J, average "
          f"power {energy / args.stop:.6e} W")


if __name__ == "__main__":
    main()
