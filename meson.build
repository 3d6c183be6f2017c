# hlle-uv's build: the Python package, and its compiled loops as one
# extension module, hlle_uv._native._loops (see docs/architecture.md, "Build").
# meson-python (pyproject.toml's build backend) runs it for `pip install`,
# `python -m build` and editable installs.
project(
  'hlle-uv',
  'c',
  # The one place the version is written: the package metadata and
  # hlle_uv.__version__ (hlle_uv/_version.py, generated below) take it.
  version: '0.1.0',
  meson_version: '>=1.3.0',
  default_options: ['c_std=c11', 'buildtype=release', 'b_ndebug=if-release', 'warning_level=1'],
)

py = import('python').find_installation(pure: false)
cc = meson.get_compiler('c')

# The loops' flags, the only place they are written.  Beyond -O3 and C11
# (default_options): no fused multiply-adds, so every sum is the one
# written, in the order written, on every CPU; no errno from libm; signed
# overflow wraps (as under CPython's own CFLAGS, which the loops were
# first built with).
loop_args = ['-ffp-contract=off', '-fno-math-errno', '-fwrapv']

py.extension_module(
  '_loops',
  'hlle_uv/_native/module.c',
  'hlle_uv/_native/checks.c',
  'hlle_uv/_native/hessian.c',
  'hlle_uv/_native/interpolate.c',
  'hlle_uv/_native/io.c',
  'hlle_uv/_native/kernels.c',
  'hlle_uv/_native/metrics.c',
  'hlle_uv/_native/normalize.c',
  'hlle_uv/_native/raster.c',
  'hlle_uv/_native/sampling.c',
  'hlle_uv/_native/topology.c',
  c_args: loop_args,
  dependencies: cc.find_library('m', required: false),
  gnu_symbol_visibility: 'hidden',
  limited_api: '3.11',
  install: true,
  subdir: 'hlle_uv/_native',
)

py.install_sources(
  configure_file(
    input: 'hlle_uv/_version.py.in',
    output: '_version.py',
    configuration: {'VERSION': meson.project_version()},
  ),
  subdir: 'hlle_uv',
)

# Every module of the package, by subpackage (a test checks these lists
# against hlle_uv/).
py.install_sources(
  'hlle_uv/__init__.py',
  'hlle_uv/atlas.py',
  'hlle_uv/errors.py',
  'hlle_uv/execution.py',
  'hlle_uv/options.py',
  'hlle_uv/packing.py',
  'hlle_uv/pipeline.py',
  'hlle_uv/starts.py',
  'hlle_uv/surface.py',
  'hlle_uv/synthetic.py',
  'hlle_uv/tolerances.py',
  subdir: 'hlle_uv',
)
py.install_sources(
  'hlle_uv/_native/__init__.py',
  'hlle_uv/_native/kernels.py',
  subdir: 'hlle_uv/_native',
)
py.install_sources(
  'hlle_uv/app/__init__.py',
  'hlle_uv/app/batch.py',
  'hlle_uv/app/compare.py',
  'hlle_uv/app/dask.py',
  'hlle_uv/app/files.py',
  'hlle_uv/app/gates.py',
  'hlle_uv/app/job.py',
  'hlle_uv/app/jsonio.py',
  'hlle_uv/app/outcomes.py',
  'hlle_uv/app/pool.py',
  'hlle_uv/app/progress.py',
  subdir: 'hlle_uv/app',
)
py.install_sources(
  'hlle_uv/cli/__init__.py',
  'hlle_uv/cli/compare.py',
  'hlle_uv/cli/map.py',
  'hlle_uv/cli/metrics.py',
  'hlle_uv/cli/options.py',
  'hlle_uv/cli/plot.py',
  'hlle_uv/cli/runner.py',
  subdir: 'hlle_uv/cli',
)
py.install_sources(
  'hlle_uv/formats/__init__.py',
  'hlle_uv/formats/atomic.py',
  'hlle_uv/formats/gltf.py',
  'hlle_uv/formats/gltf_uv.py',
  'hlle_uv/formats/obj.py',
  'hlle_uv/formats/off.py',
  'hlle_uv/formats/output.py',
  'hlle_uv/formats/ply.py',
  'hlle_uv/formats/polygons.py',
  'hlle_uv/formats/reading.py',
  'hlle_uv/formats/registry.py',
  'hlle_uv/formats/stl.py',
  'hlle_uv/formats/texture.py',
  'hlle_uv/formats/uvmesh.py',
  subdir: 'hlle_uv/formats',
)
py.install_sources(
  'hlle_uv/geometry/__init__.py',
  'hlle_uv/geometry/checks.py',
  'hlle_uv/geometry/crossings.py',
  'hlle_uv/geometry/cuts.py',
  'hlle_uv/geometry/frame.py',
  'hlle_uv/geometry/measures.py',
  'hlle_uv/geometry/topology.py',
  subdir: 'hlle_uv/geometry',
)
py.install_sources(
  'hlle_uv/hlle/__init__.py',
  'hlle_uv/hlle/estimators.py',
  'hlle_uv/hlle/extension.py',
  'hlle_uv/hlle/flatten.py',
  'hlle_uv/hlle/hessian.py',
  'hlle_uv/hlle/neighbourhoods.py',
  'hlle_uv/hlle/normalize.py',
  'hlle_uv/hlle/sampling.py',
  subdir: 'hlle_uv/hlle',
)
py.install_sources(
  'hlle_uv/linalg/__init__.py',
  'hlle_uv/linalg/cholesky.py',
  subdir: 'hlle_uv/linalg',
)
py.install_sources(
  'hlle_uv/metrics/__init__.py',
  'hlle_uv/metrics/distortion.py',
  'hlle_uv/metrics/uvmesh.py',
  subdir: 'hlle_uv/metrics',
)
py.install_sources(
  'hlle_uv/optim/__init__.py',
  'hlle_uv/optim/lbfgs.py',
  subdir: 'hlle_uv/optim',
)
py.install_sources(
  'hlle_uv/pictures/__init__.py',
  'hlle_uv/pictures/raster.py',
  'hlle_uv/pictures/render.py',
  'hlle_uv/pictures/screen.py',
  'hlle_uv/pictures/strokes.py',
  'hlle_uv/pictures/uvplot.py',
  subdir: 'hlle_uv/pictures',
)
py.install_sources(
  'hlle_uv/refine/__init__.py',
  'hlle_uv/refine/bijective.py',
  'hlle_uv/refine/budget.py',
  'hlle_uv/refine/newton.py',
  'hlle_uv/refine/polish.py',
  'hlle_uv/refine/preconditioner.py',
  'hlle_uv/refine/reference.py',
  'hlle_uv/refine/rounding.py',
  'hlle_uv/refine/stage.py',
  'hlle_uv/refine/tutte.py',
  'hlle_uv/refine/untangle.py',
  subdir: 'hlle_uv/refine',
)
