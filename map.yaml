# written by cloudgrid; origin is the lower-left pixel
image: map.pgm
mode: trinary
resolution: 0.1
origin: [-0.6000000000000001, -0.6000000000000001, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
