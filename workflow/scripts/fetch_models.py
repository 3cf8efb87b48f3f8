"""Rule fetch_models: download the configured foundation models into their models folder."""

import sys

from poseidon.core.io import write_json
from poseidon.inputs.models import fetch

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
fetched = []
for kind, model, folder in sm.params.models:
    path = fetch(kind, model, folder)
    print(f"{kind} {model}: {path}", file=sys.stderr)
    fetched.append({"kind": kind, "model": model, "path": str(path)})
write_json(sm.output[0], {"models": fetched})
