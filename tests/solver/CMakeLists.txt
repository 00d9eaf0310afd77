# solver_test: solver kernels against plain C++/Eigen references in tests/reference/.
set(SOLVER_RIGID_TESTS
  )
holocap_add_test(solver ${SOLVER_RIGID_TESTS} DEPS holocap::solver)
