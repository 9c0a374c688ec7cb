# Included from bench/CMakeLists.txt: the DDS service benchmarks (print figures, no assertions).
# Both start their own qtraj-server on a private domain, over the loopback configuration unless
# CYCLONEDDS_URI is set.
if(NOT TARGET qtraj_client OR NOT TARGET qtraj-server)
  return()
endif()
foreach(name dds_mpc_latency dds_fleet_throughput dds_mpc_loss)
  add_executable(bench_${name} ${CMAKE_CURRENT_LIST_DIR}/${name}.cpp)
  target_include_directories(bench_${name} PRIVATE ${QTRAJ_SOURCE_DIR})
  target_link_libraries(bench_${name} PRIVATE qtraj_client qtraj_mpc qtraj_task qtraj_solver)
  target_compile_definitions(bench_${name} PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}"
    QTRAJ_SERVER_PATH="$<TARGET_FILE:qtraj-server>" QTRAJ_WORKER_PATH="$<TARGET_FILE:qtraj-worker>")
  add_dependencies(bench_${name} qtraj-server qtraj-worker)
endforeach()
