# `qtraj plot` end to end (needs python3 with matplotlib, installed by scripts/setup.sh): figures
# of each model kind, an MPC run over loopback DDS (domain 219), and the failures.
if(TARGET qtraj AND TARGET qtraj-server)
  add_test(NAME qtraj_plot
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_plot.sh $<TARGET_FILE:qtraj> $<TARGET_FILE:qtraj-server>
            ${QTRAJ_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/work 219)
  set_tests_properties(qtraj_plot PROPERTIES LABELS plot TIMEOUT 180 ENVIRONMENT
    "CYCLONEDDS_URI=file://${QTRAJ_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
endif()
