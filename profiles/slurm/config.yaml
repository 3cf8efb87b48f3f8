# SLURM cluster profile:  snakemake --profile profiles/slurm --configfile my_survey.yaml
# Needs snakemake-executor-plugin-slurm (in environment.txt). Every rule is one SLURM job
# sized by its `threads` (cpus_per_task) and its `resources` (mem_mb, runtime in minutes;
# workflow/rules/resources.smk); results_dir must be on the filesystem all nodes share.
executor: slurm
# Jobs queued or running at once.
jobs: 100
# Seconds to wait for a job's outputs to appear on the shared filesystem.
latency-wait: 60
# A failed job is submitted once more, with mem_mb and runtime doubled (attempt 2).
retries: 1
keep-going: true
rerun-incomplete: true
default-resources:
  # Your partition (sinfo -s lists them); leave out to use the cluster's default one.
  # slurm_partition: "compute"
  # Where the cluster wants an account: slurm_account: "my_lab"
  mem_mb: 2000
  runtime: 30
# Seconds after submission before the first status check (the plugin's default is 40).
slurm-init-seconds-before-status-checks: 20
# Job states are read with sacct where it exists. On a cluster without accounting (no
# slurmdbd) sacct answers nothing and the run never ends: read them with squeue instead, and
# keep slurm.conf's MinJobAge above a few minutes.
# slurm-status-command: squeue
