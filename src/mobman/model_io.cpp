// The Boost serialization of pinocchio::Model lives in this translation unit only (it is the
// heaviest header set to compile).
#include "mobman/model_io.hpp"

#include <stdexcept>

#include <pinocchio/serialization.hpp>

namespace mobman {

pinocchio::Model model_from_string(const std::string& text) {
  pinocchio::Model model;
  try {
    model.loadFromString(text);
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("cannot read the serialized Pinocchio model (expected "
                                         "the text of pinocchio.Model.saveToString() from the "
                                         "same pin version): ") + e.what());
  }
  return model;
}

std::string model_to_string(const pinocchio::Model& model) { return model.saveToString(); }

}  // namespace mobman
