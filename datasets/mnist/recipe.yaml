# Recipe of the default synthetic-MNIST digit dataset (every field of mpil.builders.digits.MnistConfig).
# Build it with:  mpil build-dataset mnist --out datasets/mnist/data --per-digit 2000 --seed 0
# tests/test_mnist_builder.py checks that these values are the builder's defaults.
builder: mnist
builder_version: 2
params:
  per_digit: 2000          # samples per digit; N = 20,000, sample i is digit i mod 10
  seed: 0
  duration: 3.0            # s
  rate: 100.0              # Hz -> 301 samples
  variation: 1.0           # shape variability of the strokes
  pen_width: 2.2           # px
  pen_width_jitter: 0.4    # px, uniform +-
  rotation_deg: 8.0        # augmentation half-ranges
  shift_px: 3.0
  scale: 0.1
  shear: 0.1
  num_views: 3             # noisy views per sample
  ellipses_per_view: 2
  ellipse_radius_px: [5, 9]
  noise_std: 0.25          # of full scale
  split_fractions: [0.7, 0.15, 0.15]
  num_basis: 25            # ProDMP fit: 25 weights + goal per DoF, start point in front
  alpha: 25.0
  alpha_phase: 2.0
  basis_width: 2.0
  ridge: 1.0e-09
