"""How many of the impact-rich run's beam doSteps the shim makes (armed) vs the slave."""
import sys, pathlib, collections
from piezofmu.run.config import load_config
from piezofmu.run.simulation import simulate
from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.build import slave_module_name
config = load_config(pathlib.Path("benchmarks/impact_rich.toml"))
simulate(config, progress=False)
counts = collections.Counter()
for name in ("DrivingBeam", "PiezoBimorph"):
    cls = getattr(sys.modules[slave_module_name(name)], name)
    orig = cls.do_step
    def wrapped(self, t, h, orig=orig, name=name):
        counts[name, "slave"] += 1
        return orig(self, t, h)
    cls.do_step = wrapped
orig_step = FmuInstance.step
def step(self, h):
    counts[self.name, "all"] += 1
    return orig_step(self, h)
FmuInstance.step = step
simulate(config, progress=False)
print(dict(counts))
