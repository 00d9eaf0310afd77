# fusion_test: each kernel against its plain C++/Eigen reference in tests/reference/.
set(FUSION_VIEWS_TESTS
  )
set(FUSION_VOLUME_TESTS
  )
set(FUSION_RAYCAST_TESTS
  )
holocap_add_test(fusion ${FUSION_VIEWS_TESTS} ${FUSION_VOLUME_TESTS} ${FUSION_RAYCAST_TESTS}
  DEPS holocap::fusion)
