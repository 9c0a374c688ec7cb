# bench_manipulator: the aerial manipulator's example tasks beside the paper's figures.
add_executable(bench_manipulator ${CMAKE_CURRENT_SOURCE_DIR}/bench_manipulator.cpp)
target_link_libraries(bench_manipulator PRIVATE qtraj_task qtraj_solver)
target_compile_definitions(bench_manipulator PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}")
