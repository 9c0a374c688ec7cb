# Benchmarks: executables that print figures; never assertions on time.
add_executable(bench_tasks bench_tasks.cpp)
target_link_libraries(bench_tasks PRIVATE qtraj_task qtraj_solver)
target_compile_definitions(bench_tasks PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}")
add_executable(bench_methods bench_methods.cpp)
target_link_libraries(bench_methods PRIVATE qtraj_task qtraj_solver)
target_compile_definitions(bench_methods PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}")
include(${CMAKE_CURRENT_SOURCE_DIR}/dds.cmake OPTIONAL)
include(${CMAKE_CURRENT_SOURCE_DIR}/manipulator.cmake OPTIONAL)
