$schema: "https://json-schema.org/draft/2020-12/schema"
description: One row of objects.csv (empty optional cells are dropped before validation).
type: object
properties:
  object_id:
    description: Object id, also its folder name in the dive.
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
  cad_model:
    description: A name in the CAD registry, or a path to a mesh in meters.
    type: string
    minLength: 1
  lat: {type: number, minimum: -90, maximum: 90}
  lon: {type: number, minimum: -180, maximum: 180}
  depth_m: {type: number, minimum: 0}
  video:
    description: Clip path relative to the object folder (default video.mp4).
    type: string
  start_s: {type: number, minimum: 0}
  end_s: {type: number, exclusiveMinimum: 0}
  notes: {type: string}
required: [object_id, cad_model, lat, lon]
