# The objects of own_home in the map frame of map.yaml (x, y in metres: cell centres);
# read by jaxplace convert-map --objects.
name: own_home
objects:
- name: bed
  class: bed
  position: [-1.125, 3.125]
  help: true
- name: wardrobe
  class: wardrobe
  position: [0.375, 3.625]
  help: false
- name: toilet
  class: toilet
  position: [2.625, 3.375]
  help: false
- name: sink
  class: washbasin
  position: [1.375, 2.125]
  help: false
- name: shower
  class: bathtub
  position: [1.375, 3.375]
  help: true
- name: desk chair
  class: chair
  position: [4.625, 2.875]
  help: false
- name: laptop
  class: laptop
  position: [5.375, 3.125]
  help: false
- name: sofa
  class: sofa
  position: [-0.625, -0.875]
  help: true
- name: kitchen table
  class: table
  position: [3.125, -0.125]
  help: false
- name: fridge
  class: refrigerator
  position: [5.625, 1.125]
  help: true
- name: coffee machine
  class: coffee machine
  position: [4.125, 1.375]
  help: true
- name: cupboard
  class: cupboard
  position: [4.875, 1.375]
  help: false
- name: microwave
  class: microwave
  position: [3.375, 1.375]
  help: true
waypoints:
- [0.125, 0.375]
- [2.125, 0.375]
- [4.375, 0.625]
- [1.625, -0.625]
