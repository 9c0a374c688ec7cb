# qtraj-server (DDS side: admission, queue, replies, heartbeat) and qtraj-worker (one solver per
# process, no DDS). The worker is a separate executable so that Ipopt/MUMPS never share a process
# and the server never forks itself.
add_library(qtraj_mpc STATIC mpc_session.cpp)
target_include_directories(qtraj_mpc PUBLIC ${QTRAJ_SOURCE_DIR})
target_link_libraries(qtraj_mpc PUBLIC qtraj_task qtraj_solver)

add_executable(qtraj-worker worker_main.cpp worker_protocol.cpp)
target_include_directories(qtraj-worker PRIVATE ${QTRAJ_SOURCE_DIR})
target_link_libraries(qtraj-worker PRIVATE qtraj_mpc qtraj_task qtraj_solver nlohmann_json::nlohmann_json)
set_target_properties(qtraj-worker PROPERTIES ENABLE_EXPORTS ON)  # named frames in crash backtraces

add_executable(qtraj-server server_main.cpp service.cpp request_mapping.cpp worker_pool.cpp worker_protocol.cpp
  check_figures.cpp fleet.cpp)
target_include_directories(qtraj-server PRIVATE ${QTRAJ_SOURCE_DIR})
target_link_libraries(qtraj-server PRIVATE qtraj_idl nlohmann_json::nlohmann_json CLI11::CLI11
  Threads::Threads)
# The server finds its worker next to itself.
add_dependencies(qtraj-server qtraj-worker)
install(TARGETS qtraj-server qtraj-worker RUNTIME DESTINATION bin)
