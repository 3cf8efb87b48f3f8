$schema: "https://json-schema.org/draft/2020-12/schema"
description: gt.json, labelled poses of one object (manual labels or synthetic truth).
$defs:
  mat4:
    type: array
    items:
      type: array
      items: {type: number}
      minItems: 4
      maxItems: 4
    minItems: 4
    maxItems: 4
  mat3:
    type: array
    items:
      type: array
      items: {type: number}
      minItems: 3
      maxItems: 3
    minItems: 3
    maxItems: 3
type: object
properties:
  units: {const: m}
  burial_depth_m: {type: number, minimum: 0}
  K: {$ref: "#/$defs/mat3"}
  camera:
    description: The lens, as dive.yaml's camera (COLMAP's model and parameters, OpenCV pixels).
    type: object
    properties:
      model: {type: string}
      params:
        type: array
        items: {type: number}
    required: [model, params]
  frames:
    type: object
    additionalProperties:
      type: object
      properties:
        T_obj2cam: {$ref: "#/$defs/mat4"}
        T_floor2cam: {$ref: "#/$defs/mat4"}
      required: [T_obj2cam]
required: [units, frames]
