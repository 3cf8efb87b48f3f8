"""Write the rule's ``params.report`` (computed when the DAG was built) as JSON."""

import sys

from poseidon.core.io import write_json

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
write_json(snakemake.output[0], snakemake.params.report)  # noqa: F821
