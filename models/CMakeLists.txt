# Continuous dynamics; no solver. Header-only models, plus the aerial manipulator whose arm is
# read from a URDF (urdfdom) in aerial_manipulator.cpp.
find_package(PkgConfig REQUIRED)
pkg_check_modules(URDFDOM REQUIRED IMPORTED_TARGET GLOBAL urdfdom)
add_library(qtraj_models STATIC ${CMAKE_CURRENT_SOURCE_DIR}/aerial_manipulator.cpp)
target_include_directories(qtraj_models PUBLIC ${QTRAJ_SOURCE_DIR})
target_compile_definitions(qtraj_models PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}")
target_link_libraries(qtraj_models PUBLIC Eigen3::Eigen PRIVATE PkgConfig::URDFDOM)
set_target_properties(qtraj_models PROPERTIES POSITION_INDEPENDENT_CODE ON)
