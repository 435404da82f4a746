# Simulated monocular depth, second corruption family (imengine_core/perception/depth.py):
# a monotone non-linear curve of depth, a relative bias per object segment, the affine
# family's warp / noise / edge bleeding, holes (NaN), then an unknown affine s·D + b.
# Select it with `--depth-config assets/configs/depth_nonlinear.yaml`.
backend: simulated
corruption: nonlinear
# shared with the affine family (its defaults)
scale_range: [0.5, 2.0]          # [-] unknown affine scale s
shift_range: [-0.3, 0.3]         # [m] unknown affine shift b
warp_amplitude: 0.02             # [-] peak relative low-frequency warp
warp_cells: 2
noise_std: 0.003                 # [m] Gaussian noise (in the curved metric domain)
bleed_px: 3                      # [px] blur band around discontinuities
edge_threshold: 0.02             # [m] 3x3 depth range that is a discontinuity
# nonlinear family
gamma_range: [1.15, 1.5]         # [-] power-curve exponent magnitude (inverted with prob. 1/2)
disparity_shift_range: [0.0, 0.3]  # [-] disparity shift, relative to the median inverse depth
object_bias: 0.02                # [-] peak relative depth offset per object segment
object_crease: 0.02              # [1/px^2] relative Laplacian of inverse depth that cuts segments
object_close_px: 2               # [px] boundary dilation closing segment gaps
object_min_px: 50                # [px] smaller segments join their nearest neighbour
hole_fraction: 0.03              # [-] fraction of valid pixels returned as NaN
hole_cells: 24                   # hole blob control grid (more: smaller blobs)
hole_texture_weight: 0.5         # [-] pull of holes towards low-texture / specular pixels
