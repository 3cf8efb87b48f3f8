$schema: "https://json-schema.org/draft/2020-12/schema"
description: dive.yaml, the description of one ROV survey dive.
type: object
properties:
  name:
    description: Dive id used in results/ paths.
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
  date:
    description: Survey date (YYYY-MM-DD).
    type: string
    pattern: "^[0-9]{4}-[0-9]{2}-[0-9]{2}$"
  overlay_mask:
    description: PNG in the dive folder, white where HUD text or ROV hardware is burned in.
    type: [string, "null"]
  crop:
    description: "[x0, y0, x1, y1] pixel box kept from every frame, applied first."
    type: [array, "null"]
    items: {type: integer, minimum: 0}
    minItems: 4
    maxItems: 4
  camera:
    description: >-
      Known calibration of the full frame in COLMAP's terms (parameter order of the model,
      OpenCV pixels), e.g. {model: OPENCV, params: [fx, fy, cx, cy, k1, k2, p1, p2]}, held
      fixed; or only its principal point, {principal_point: [cx, cy]} (and optionally the
      model), held while structure-from-motion estimates the focal length and distortion; null
      lets structure-from-motion estimate all of it.
    type: [object, "null"]
    properties:
      model:
        enum: [SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV, OPENCV_FISHEYE]
      params:
        type: array
        items: {type: number}
        minItems: 3
        maxItems: 12
      principal_point:
        type: array
        items: {type: number}
        minItems: 2
        maxItems: 2
    anyOf:
      - required: [model, params]
      - required: [principal_point]
    additionalProperties: false
  frame_step_s:
    description: Sampling step in seconds for video clips.
    type: number
    exclusiveMinimum: 0
  dump_years:
    description: First and last year of dumping, to turn burial depth into a rate.
    type: [array, "null"]
    items: {type: integer, minimum: 1800, maximum: 2100}
    minItems: 2
    maxItems: 2
  synthetic:
    description: Generator parameters, present on synthetic dives only.
    type: object
required: [name, date]
