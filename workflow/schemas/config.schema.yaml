$schema: "https://json-schema.org/draft/2020-12/schema"
description: Configuration of the PoseIDON burial-mapping workflow (config/config.yaml).
type: object
properties:
  dives:
    description: Dive directories to process (each holds dive.yaml and objects.csv).
    type: array
    items: {type: string, minLength: 1}
    minItems: 1
  results_dir:
    description: Folder that receives every output.
    type: string
    minLength: 1
  cad_registry:
    description: The CAD model registry (models.yaml); cad_model names refer to its entries.
    type: string
    minLength: 1
  frames:
    description: Frame sampling and blur rejection.
    type: object
    properties:
      blur_ratio: {type: number, minimum: 0, maximum: 1}
      jpeg_quality: {type: integer, minimum: 50, maximum: 100}
    additionalProperties: false
  preprocess:
    description: Crop and overlay inpainting.
    type: object
    properties:
      detect_overlay: {type: boolean}
      inpaint_radius: {type: integer, minimum: 1}
      mask_dilate_px: {type: integer, minimum: 0}
    additionalProperties: false
  sfm: {type: object}
  dense: {type: object}
  segment_cloud: {type: object}
  segment: {type: object}
  templates: {type: object}
  coarse_pose: {type: object}
  scale:
    description: Scale recovery from the monocular poses.
    type: object
    properties:
      threshold_m: {type: number, exclusiveMinimum: 0}
      iterations: {type: integer, minimum: 1}
      min_frames: {type: integer, minimum: 2}
      seed: {type: integer}
    additionalProperties: false
  refine_pose:
    description: ICP and rotation averaging.
    type: object
    properties:
      icp: {type: boolean}
      icp_t_std: {type: number, exclusiveMinimum: 0}
      icp_rounds: {type: integer, minimum: 1}
      icp_samples: {type: integer, minimum: 100}
      icp_max_points: {type: integer, minimum: 100}
      min_cloud_points: {type: integer, minimum: 3}
      rotation_threshold_rad: {type: number, exclusiveMinimum: 0}
      seed: {type: integer}
    additionalProperties: false
  burial:
    description: Seafloor plane and burial measures.
    type: object
    properties:
      plane_threshold_m: {type: number, exclusiveMinimum: 0}
      plane_iterations: {type: integer, minimum: 1}
      floor_radius_m: {type: number, exclusiveMinimum: 0}
      min_floor_points: {type: integer, minimum: 3}
      min_frames: {type: integer, minimum: 1}
      seed: {type: integer}
    additionalProperties: false
  evaluate:
    description: Scoring against labels.
    type: object
    properties:
      vsd: {type: boolean}
    additionalProperties: false
  sample_dive:
    description: Parameters of the synthetic sample dive made by `snakemake sample_dive`.
    type: object
    properties:
      out: {type: string, minLength: 1}
      seed: {type: integer, minimum: 0}
      objects: {type: integer, minimum: 1}
      difficulty: {enum: [easy, normal, hard]}
      frames: {type: [integer, "null"], minimum: 2}
      width: {type: integer, minimum: 64}
      height: {type: integer, minimum: 64}
      models:
        type: [array, "null"]
        items: {type: string}
    required: [out, seed, objects, difficulty, width, height]
    additionalProperties: false
required: [dives, results_dir, cad_registry]
