# Software environment for `snakemake --sdm conda` (cluster runs); the same pins as environment.txt.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -r ../../environment.txt
      - -e ../..
