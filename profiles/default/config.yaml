# Default workflow profile (picked up by snakemake automatically).
# One broken object never stops the others: its job fails, the rest of the dive goes on.
keep-going: true
rerun-incomplete: true
