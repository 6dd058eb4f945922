# The C real-time core: a static library in C99 (controllers, plant simulator, PRNG, the tick;
# the phase tracker, schedule player and supervisor when their sources are present), and the
# CPython binding actuator_rt._rtcore over it.  The tick is compiled without FP contraction so
# that it rounds exactly like the plain-Python reference (actuator_rt/reference_tick.py).
cc = meson.get_compiler('c')
m_dep = cc.find_library('m', required: false)

rt_c_args = cc.get_supported_arguments(['-ffp-contract=off', '-fno-math-errno'])

rt_sources = files('rt_common.c', 'pid.c', 'rst.c', 'zpetc.c', 'ssf.c', 'repetitive.c',
                   'rt_ctrl.c', 'prng.c', 'plant.c', 'rt_sil.c', 'tracker.c', 'player.c',
                   'supervisor.c', 'rt_tick.c', 'cut.c', 'dry_run.c', 'spindle_drive.c',
                   'encoder_sim.c', 'cnc_motion.c')
rt_c_args += ['-DRT_HAVE_TICK=1', '-DRT_HAVE_PLANT=1']

# Hidden visibility: inside the extension module the core's calls are direct, not through the
# PLT (the tick calls the tracker, player, supervisor and controllers once each per tick).
rtcore_lib = static_library('rtcore', rt_sources,
  c_args: rt_c_args,
  dependencies: m_dep,
  pic: true,
  gnu_symbol_visibility: 'hidden',
  install: false)

py.extension_module('_rtcore', '_rtcore.c',
  c_args: rt_c_args,
  link_with: rtcore_lib,
  dependencies: [py.dependency(), m_dep],
  subdir: 'actuator_rt',
  install: true)
