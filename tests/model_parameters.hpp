#pragma once
// Test helpers over a model type's parameter list (models/model_traits.hpp): the default vector
// and the index of a named parameter. Shared by the integrator and Gauss-Newton tests.
#include <string>

#include <Eigen/Core>

namespace qtraj::test {

template <class Model>
Eigen::VectorXd default_parameters(const Model& model) {
  Eigen::VectorXd p(model.parameters().size());
  for (size_t i = 0; i < model.parameters().size(); ++i) p[i] = model.parameters()[i].default_value;
  return p;
}

// -1 when the model has no such parameter (the tests only ask for names they know).
template <class Model>
int parameter_index(const Model& model, const std::string& name) {
  for (size_t i = 0; i < model.parameters().size(); ++i)
    if (model.parameters()[i].name == name) return static_cast<int>(i);
  return -1;
}

}  // namespace qtraj::test
