import sys, json, time
sys.path.insert(0, "benchmarks")
import quality as Q
from graspd_jax.config import Config
variants = {
  "base": {},
  "tips1": {"weights": {"fingertips": 1.0}},
  "sq30": {"execution": {"squeeze_force": 30.0}},
  "tips1_sq30": {"weights": {"fingertips": 1.0}, "execution": {"squeeze_force": 30.0}},
}
names = sys.argv[1].split(",")
sizes = [float(s) for s in sys.argv[2].split(",")]
n = int(sys.argv[3])
out = {}
for k, v in variants.items():
    base = Config().replace(optim={"steps": 400}, **v)
    t = time.time()
    rows = Q.run(names, sizes, n, 400, "none", base)
    o = Q.overall(rows)
    out[k] = o
    print("VARIANT", k, json.dumps({kk: (round(vv, 3) if isinstance(vv, float) else vv) for kk, vv in o.items()}), round(time.time()-t, 1), flush=True)
