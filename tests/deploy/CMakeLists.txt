# deploy_install: `cmake --install` into a temporary prefix; the installed server starts from its
# installed configuration (loopback transport), the installed client plans through it, SIGTERM
# stops it. It installs this build, so the programs must be built first (ctest runs after the
# build; FIXTURES are not needed).
if(TARGET qtraj AND TARGET qtraj-server)
  add_test(NAME deploy_install
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${QTRAJ_SOURCE_DIR} ${CMAKE_BINARY_DIR})
  set_tests_properties(deploy_install PROPERTIES LABELS "dds;deploy" TIMEOUT 120
    ENVIRONMENT "CYCLONEDDS_URI=file://${QTRAJ_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")

  # deploy_lan_netns: server, second server, ground station and vehicle as network namespaces on
  # one bridge (10.213.0.0/24, the test's own), deploy/cyclonedds-lan.xml with the interface named
  # per namespace (QTRAJ_DDS_INTERFACE): plan, MPC, failover. Needs root, else skipped (77).
  add_test(NAME deploy_lan_netns
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/netns_test.sh ${QTRAJ_SOURCE_DIR}
      $<TARGET_FILE:qtraj> $<TARGET_FILE:qtraj-server>)
  set_tests_properties(deploy_lan_netns PROPERTIES LABELS "dds;deploy" TIMEOUT 120 SKIP_RETURN_CODE 77)
endif()
