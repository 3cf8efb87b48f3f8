$schema: "https://json-schema.org/draft/2020-12/schema"
description: One row of an object's nav.csv (ROV navigation, one row per frame or time).
type: object
properties:
  frame: {type: string}
  time: {type: number}
  lat: {type: number, minimum: -90, maximum: 90}
  lon: {type: number, minimum: -180, maximum: 180}
  depth_m: {type: number, minimum: 0}
  heading_deg: {type: number, minimum: -360, maximum: 360}
required: [time, lat, lon]
