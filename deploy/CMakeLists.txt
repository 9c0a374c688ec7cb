# `cmake --install`: configuration files, the systemd unit and the sysusers entry
# (deploy/install.cmake writes them with the paths of the prefix), the models the workers read,
# and the deployment guide. The programs install from server/ and client/.
install(CODE "set(QTRAJ_DEPLOY_SOURCE \"${CMAKE_CURRENT_SOURCE_DIR}\")")
install(SCRIPT ${CMAKE_CURRENT_SOURCE_DIR}/install.cmake)
install(DIRECTORY ${QTRAJ_SOURCE_DIR}/models/urdf DESTINATION share/qtraj/models)
install(FILES ${QTRAJ_SOURCE_DIR}/docs/deployment.md ${QTRAJ_SOURCE_DIR}/docs/service.md
  DESTINATION share/doc/qtraj)
