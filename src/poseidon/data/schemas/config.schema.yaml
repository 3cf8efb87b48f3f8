$schema: "https://json-schema.org/draft/2020-12/schema"
description: Configuration of the PoseIDON burial-mapping workflow (config/config.yaml).
type: object
properties:
  dives:
    description: Dive directories to process (each holds dive.yaml and objects.csv).
    type: array
    items: {type: string, minLength: 1}
    minItems: 1
  templates_dir:
    description: Folder of the template sets, shared between runs (null for results_dir/templates).
    type: [string, "null"]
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
      max_frames: {type: [integer, "null"], minimum: 3}
    additionalProperties: false
  preprocess:
    description: Crop and overlay inpainting.
    type: object
    properties:
      detect_overlay: {type: boolean}
      inpaint_radius: {type: integer, minimum: 1}
      mask_dilate_px: {type: integer, minimum: 0}
    additionalProperties: false
  sfm:
    description: Structure-from-motion with COLMAP (paper 3.7).
    type: object
    properties:
      camera_model:
        enum: [SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV, OPENCV_FISHEYE]
      refine_principal_point: {type: boolean}
      principal_point_min_frames: {type: integer, minimum: 2}
      focal_length_factor: {type: number, exclusiveMinimum: 0}
      retry_focal_factors:
        type: array
        items: {type: number, exclusiveMinimum: 0}
      retry_below: {type: number, minimum: 0, maximum: 1}
      mapper: &mapper_thresholds
        type: object
        properties:
          init_min_num_inliers: {type: integer, minimum: 1}
          abs_pose_min_num_inliers: {type: integer, minimum: 4}
          abs_pose_min_inlier_ratio: {type: number, minimum: 0, maximum: 1}
        additionalProperties: false
      relaxed_mapper: *mapper_thresholds
      min_registered_fraction: {type: number, minimum: 0, maximum: 1}
      max_num_features: {type: integer, minimum: 100}
      peak_threshold: {type: number, exclusiveMinimum: 0}
      clahe_clip: {type: number, minimum: 0}
      matching: {enum: [retrieval, sequential, exhaustive]}
      overlap: {type: integer, minimum: 1}
      quadratic_overlap: {type: boolean}
      loop_pairs: {type: integer, minimum: 0}
      vocabulary_words: {type: integer, minimum: 2}
      min_num_inliers: {type: integer, minimum: 5}
      seed: {type: integer, minimum: 0}
      deterministic: {type: boolean}
      ba_function_tolerance: {type: number, minimum: 0}
      ba_skip_redundant_points: {type: boolean}
      final_loss: {enum: [trivial, soft_l1, cauchy, huber]}
      final_loss_scale_px: {type: number, exclusiveMinimum: 0}
      device: {enum: [auto, cpu, cuda]}
    additionalProperties: false
  undistort:
    description: The lens taken out of the frames after structure-from-motion.
    type: object
    properties:
      max_shift_px: {type: number, minimum: 0}
    additionalProperties: false
  dense:
    description: Dense point cloud (paper 3.7); one backend, its own options below it.
    type: object
    properties:
      backend:
        description: auto, or a backend of poseidon.reconstruct.dense (checked when the DAG is built).
        type: string
        minLength: 1
      cpu:
        description: Options of the cpu backend, checked against its default_conf.
        type: object
      patchmatch:
        description: Options of the patchmatch backend, checked against its default_conf.
        type: object
    additionalProperties: false
  segment_cloud:
    description: Object and floor points of the dense cloud, by the masks (paper 3.7).
    type: object
    properties:
      min_ratio: {type: number, minimum: 0, maximum: 1}
      min_views: {type: integer, minimum: 1}
      occlusion_tol: {type: [number, "null"], exclusiveMinimum: 0}
      zbuffer_scale: {type: number, exclusiveMinimum: 0, maximum: 1}
      outlier_neighbors: {type: integer, minimum: 1}
      outlier_std_ratio: {type: [number, "null"], exclusiveMinimum: 0}
    additionalProperties: false
  segment:
    description: Object masks (paper 3.6); one backend per object, overridable per dive/object.
    type: object
    properties:
      backend:
        description: A backend of poseidon.segment (checked when the DAG is built).
        type: string
        minLength: 1
      hull: {type: boolean}
      overrides:
        description: Settings per dive name or per <dive>/<object>, merged over these.
        type: object
        additionalProperties: {type: object}
      grounded_sam:
        description: Options of the grounded_sam backend, checked against its default_conf.
        type: object
      geometric:
        description: Options of the geometric backend, checked against its default_conf.
        type: object
      provided: {type: object, additionalProperties: false}
    additionalProperties: false
  templates:
    description: FoundPose template onboarding, once per CAD model (paper 3.8).
    type: object
    properties:
      backend:
        description: A backend of poseidon.pose.features (checked when the DAG is built).
        type: string
        minLength: 1
      dinov2:
        type: object
        properties:
          models:
            type: object
            properties:
              dinov2: {type: string, minLength: 1}
            additionalProperties: false
          models_dir: {type: string, minLength: 1}
          layer: {type: integer, minimum: 0}
          device: {type: string, minLength: 1}
          batch_size: {type: integer, minimum: 1}
        additionalProperties: false
      silhouette:
        description: Options of the silhouette backend, checked against its default_conf.
        type: object
      n_viewpoints: {type: integer, minimum: 1}
      n_inplane: {type: integer, minimum: 1}
      crop_size: {type: integer, minimum: 28, multipleOf: 14}
      crop_rel_pad: {type: number, minimum: 0}
      distance_diameters: {type: number, exclusiveMinimum: 0.5}
      pca_components: {type: integer, minimum: 1}
      n_words: {type: integer, minimum: 1}
      tfidf_k: {type: integer, minimum: 1}
      seed: {type: integer, minimum: 0}
    additionalProperties: false
  coarse_pose:
    description: Monocular pose hypotheses per frame (paper 3.8).
    type: object
    properties:
      n_hypotheses: {type: integer, minimum: 1}
      top_k_matches: {type: integer, minimum: 6}
      ransac_iterations: {type: integer, minimum: 1}
      ransac_threshold_px: {type: number, exclusiveMinimum: 0}
      refine_lm: {type: boolean}
      contour_iterations: {type: integer, minimum: 0}
      contour_sigma_px: {type: number, exclusiveMinimum: 0}
      floor_side_deg: {type: number, minimum: 0, maximum: 180}
      mask_margin_m: {type: number, minimum: 0}
      min_mask_px: {type: integer, minimum: 1}
    additionalProperties: false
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
      icp_cost_tau_m: {type: number, exclusiveMinimum: 0}
      icp_cost_margin: {type: number, minimum: 0}
      icp_axial_min_points: {type: integer, minimum: 0}
      icp_axial_tol_m: {type: number, exclusiveMinimum: 0}
      icp_group_m: {type: number, minimum: 0}
      icp_group_deg: {type: number, minimum: 0}
      icp_probe_points: {type: integer, minimum: 0}
      icp_probe_rounds: {type: integer, minimum: 0}
      icp_mode_margin: {type: number, minimum: 0, maximum: 1}
      icp_mode_min: {type: integer, minimum: 1}
      icp_mode_iou_ratio: {type: number, minimum: 0}
      basin_search: {type: boolean}
      basin_shifts:
        type: array
        items: {type: number, exclusiveMinimum: 0, maximum: 1}
      basin_margin: {type: number, minimum: 0, maximum: 1}
      basin_floor_points: {type: integer, minimum: 100}
      rotation_threshold_rad: {type: number, exclusiveMinimum: 0}
      rank_votes: {type: boolean}
      coat_m: {type: number, minimum: 0, maximum: 0.2}
      size_correction: {type: boolean}
      size_correction_max: {type: number, exclusiveMinimum: 0}
      size_inside_m: {type: [number, 'null'], exclusiveMinimum: 0}
      size_inside_tail_sigmas: {type: number, minimum: 0}
      size_inside_min_tail: {type: number, minimum: 0, maximum: 1}
      size_inside_min_diameter_m: {type: number, minimum: 0}
      size_samples: {type: integer, minimum: 100}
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
      support_tol_m: {type: number, exclusiveMinimum: 0}
      bootstrap: {type: integer, minimum: 10}
      interval_z: {type: number, exclusiveMinimum: 0}
      confidence:
        type: object
        properties:
          weights:
            type: object
            properties:
              depth_spread: {type: number, minimum: 0}
              icp_depth_change: {type: number, minimum: 0}
              scale_depth_sigma: {type: number, minimum: 0}
              plane_rmse: {type: number, minimum: 0}
              floor_gap: {type: number, minimum: 0}
              cloud_unexplained: {type: number, minimum: 0}
              cloud_mostly_unexplained: {type: number, minimum: 0}
              cad_unseen: {type: number, minimum: 0}
              cad_mostly_unseen: {type: number, minimum: 0}
              rotation_outliers: {type: number, minimum: 0}
              scale_outliers: {type: number, minimum: 0}
              size_mismatch: {type: number, minimum: 0}
              silhouette_miss: {type: number, minimum: 0}
              silhouette_poor: {type: number, minimum: 0}
              upright_slender: {type: number, minimum: 0}
            additionalProperties: false
          threshold_m: {type: number, exclusiveMinimum: 0}
        required: [weights, threshold_m]
        additionalProperties: false
      seed: {type: integer}
    additionalProperties: false
  evaluate:
    description: Scoring against labels.
    type: object
    properties:
      vsd: {type: boolean}
    additionalProperties: false
  survey:
    description: The dive's burial table, regions, maps and QA pictures.
    type: object
    properties:
      region_distance_m: {type: number, exclusiveMinimum: 0}
      min_region_objects: {type: integer, minimum: 1}
      reference_rates_cm_yr:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        minItems: 1
      map:
        type: object
        properties:
          depth_limits_m:
            type: [array, "null"]
            items: {type: number, minimum: 0}
            minItems: 2
            maxItems: 2
          colormap: {type: string, minLength: 1}
          label_objects: {type: integer, minimum: 0}
          tiles: {type: [string, "null"]}
          thumbnail_px: {type: integer, minimum: 64}
        additionalProperties: false
      qa:
        type: object
        properties:
          n_frames: {type: integer, minimum: 1}
          tile_width: {type: integer, minimum: 64}
          grid_step_m: {type: number, exclusiveMinimum: 0}
          grid_half_m: {type: number, exclusiveMinimum: 0}
        additionalProperties: false
    additionalProperties: false
  export:
    description: Exports of the dive's poses for other tools.
    type: object
    properties:
      bop:
        type: object
        properties:
          enabled: {type: boolean}
          method: {type: string, pattern: "^[A-Za-z0-9]+$"}
        additionalProperties: false
    additionalProperties: false
  uncertainty:
    description: Burial depth spread over random subsets of the frames.
    type: object
    properties:
      enabled: {type: boolean}
      n_subsets: {type: integer, minimum: 2}
      fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
      seed: {type: integer}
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
      lens: {enum: [rov, wide, pinhole]}
    required: [out, seed, objects, difficulty, width, height]
    additionalProperties: false
required: [dives, results_dir, cad_registry, undistort]
