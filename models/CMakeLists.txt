# Header-only continuous dynamics; no solver, no I/O.
add_library(qtraj_models INTERFACE)
target_include_directories(qtraj_models INTERFACE ${QTRAJ_SOURCE_DIR})
target_link_libraries(qtraj_models INTERFACE Eigen3::Eigen)
