# Snakemake cluster profile: the same sweep on a SLURM cluster, unchanged.
#   snakemake -s workflows/Snakefile --profile workflows/profiles/slurm --config rig=gangue_elbow
# Needs the snakemake-executor-plugin-slurm package on the login node.
executor: slurm
jobs: 50
latency-wait: 60
retries: 1
default-resources:
  slurm_partition: "standard"
  runtime: 120
  mem_mb: 4000
  cpus_per_task: 1
set-resources:
  cfd_dem_case:
    runtime: 240
