// Loading the Pinocchio model that Python built (Model.saveToString(), Boost text archive), so
// C++ never parses URDF (one parser, and no clash between urdfdom's and Pinocchio's urdf::).
#pragma once

#include <string>

#include <pinocchio/multibody/model.hpp>

namespace mobman {

// The model serialized by pinocchio.Model.saveToString() in Python. Throws std::runtime_error
// naming the problem when the text is not such a model.
pinocchio::Model model_from_string(const std::string& text);

// Its inverse, for tests: pinocchio.Model.loadFromString() reads it.
std::string model_to_string(const pinocchio::Model& model);

}  // namespace mobman
