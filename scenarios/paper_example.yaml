# The paper's worked example: ten points in a plane (Table 1), local metres x east, y north.
# Improved Prim gives V7-V10-V4-V6-V5-V1-V9-V2-V3-V8, the optimum (234.68 on the rounded
# Table 2 matrix, 234.67 on the exact distances).
name: paper_example
description: Zhou et al., worked example (Tables 1 and 2)
targets:
  - {name: V1, x: 42, y: 83}
  - {name: V2, x: 85, y: 104}
  - {name: V3, x: 96, y: 78}
  - {name: V4, x: 73, y: 47}
  - {name: V5, x: 52, y: 72}
  - {name: V6, x: 69, y: 70}
  - {name: V7, x: 40, y: 23}
  - {name: V8, x: 105, y: 38}
  - {name: V9, x: 55, y: 103}
  - {name: V10, x: 70, y: 21}
