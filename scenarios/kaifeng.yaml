# Eleven reconnaissance targets on the Henan University campus, Kaifeng: the paper's
# Table 4 (longitude and latitude in degrees, CGCS2000, height 0 m).
name: kaifeng
description: Henan University, Kaifeng - the paper's eleven test targets (Table 4)
planner:
  algorithm: improved_prim
  endpoints: free
targets:
  - {name: A, lon: 114.3194, lat: 34.8249}
  - {name: B, lon: 114.3191, lat: 34.8253}
  - {name: C, lon: 114.3191, lat: 34.8257}
  - {name: D, lon: 114.3193, lat: 34.8270}
  - {name: E, lon: 114.3198, lat: 34.8277}
  - {name: F, lon: 114.3169, lat: 34.8274}
  - {name: G, lon: 114.3177, lat: 34.8259}
  - {name: H, lon: 114.3163, lat: 34.8246}
  - {name: I, lon: 114.3157, lat: 34.8246}
  - {name: J, lon: 114.3155, lat: 34.8236}
  - {name: K, lon: 114.3168, lat: 34.8230}
