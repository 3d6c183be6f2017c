# hlle-uv's build: the Python package, and its compiled loops as one
# extension module, hlle_uv._native (see docs/architecture.md, "Build").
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
  '_native',
  'hlle_uv/native/module.c',
  'hlle_uv/native/checks.c',
  'hlle_uv/native/hessian.c',
  'hlle_uv/native/interpolate.c',
  'hlle_uv/native/io.c',
  'hlle_uv/native/kernels.c',
  'hlle_uv/native/metrics.c',
  'hlle_uv/native/normalize.c',
  'hlle_uv/native/raster.c',
  'hlle_uv/native/sampling.c',
  'hlle_uv/native/topology.c',
  c_args: loop_args,
  dependencies: cc.find_library('m', required: false),
  gnu_symbol_visibility: 'hidden',
  limited_api: '3.11',
  install: true,
  subdir: 'hlle_uv',
)

py.install_sources(
  configure_file(
    input: 'hlle_uv/_version.py.in',
    output: '_version.py',
    configuration: {'VERSION': meson.project_version()},
  ),
  subdir: 'hlle_uv',
)

# Every module of the package (a test checks this list against hlle_uv/).
py.install_sources(
  'hlle_uv/__init__.py',
  'hlle_uv/atomic.py',
  'hlle_uv/batch.py',
  'hlle_uv/checks.py',
  'hlle_uv/cli.py',
  'hlle_uv/compare.py',
  'hlle_uv/errors.py',
  'hlle_uv/files.py',
  'hlle_uv/hessian.py',
  'hlle_uv/interpolate.py',
  'hlle_uv/io.py',
  'hlle_uv/kernels.py',
  'hlle_uv/mesh.py',
  'hlle_uv/metrics.py',
  'hlle_uv/native.py',
  'hlle_uv/normalize.py',
  'hlle_uv/pipeline.py',
  'hlle_uv/plot.py',
  'hlle_uv/raster.py',
  'hlle_uv/refine.py',
  'hlle_uv/render.py',
  'hlle_uv/sampling.py',
  'hlle_uv/scaffold.py',
  'hlle_uv/synthetic.py',
  'hlle_uv/texture.py',
  'hlle_uv/threads.py',
  'hlle_uv/tolerances.py',
  'hlle_uv/topology.py',
  'hlle_uv/uvstats.py',
  subdir: 'hlle_uv',
)
